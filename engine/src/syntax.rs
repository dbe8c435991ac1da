//! A spanned parser for the RON subset graph files use, so every diagnostic can point at the
//! offending text. Values re-emit as RON (`to_ron`) for serde to deserialize.

use crate::source::{Diagnostic, FileId, Span};

/// A parsed value with the byte range it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Value {
    pub kind: ValueKind,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: String,
    pub name_span: Span,
    pub value: Value,
}

#[derive(Debug, Clone, PartialEq)]
pub enum ValueKind {
    /// A string; `raw` is the source text including quotes.
    Str { value: String, raw: String },
    Number(String),
    Bool(bool),
    /// A bare identifier: unit enum variants, `None`, `inf`, `NaN`.
    Ident(String),
    Some(Box<Value>),
    Struct { name: Option<String>, fields: Vec<Field> },
    Tuple { name: Option<String>, items: Vec<Value> },
    List(Vec<Value>),
    Map(Vec<(Value, Value)>),
}

impl Value {
    pub fn as_str(&self) -> Option<&str> {
        match &self.kind {
            ValueKind::Str { value, .. } => Some(value),
            _ => None,
        }
    }
    /// A map key given as a string or bare identifier.
    pub fn as_key(&self) -> Option<&str> {
        match &self.kind {
            ValueKind::Str { value, .. } => Some(value),
            ValueKind::Ident(name) => Some(name),
            _ => None,
        }
    }
    pub fn fields(&self) -> Option<&[Field]> {
        match &self.kind {
            ValueKind::Struct { fields, .. } => Some(fields),
            _ => None,
        }
    }
    pub fn describe(&self) -> &'static str {
        match &self.kind {
            ValueKind::Str { .. } => "a string",
            ValueKind::Number(_) => "a number",
            ValueKind::Bool(_) => "a boolean",
            ValueKind::Ident(_) => "an identifier",
            ValueKind::Some(_) => "`Some(..)`",
            ValueKind::Struct { .. } => "a struct `(..)`",
            ValueKind::Tuple { .. } => "a tuple",
            ValueKind::List(_) => "a list `[..]`",
            ValueKind::Map(_) => "a map `{..}`",
        }
    }

    /// Re-emits the value as compact RON.
    pub fn to_ron(&self) -> String {
        let mut s = String::new();
        self.write_ron(&mut s);
        s
    }

    fn write_ron(&self, out: &mut String) {
        match &self.kind {
            ValueKind::Str { raw, .. } => out.push_str(raw),
            ValueKind::Number(n) => out.push_str(n),
            ValueKind::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
            ValueKind::Ident(i) => out.push_str(i),
            ValueKind::Some(v) => {
                out.push_str("Some(");
                v.write_ron(out);
                out.push(')');
            }
            ValueKind::Struct { name, fields } => {
                if let Some(n) = name {
                    out.push_str(n);
                }
                out.push('(');
                for (i, f) in fields.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    out.push_str(&f.name);
                    out.push(':');
                    f.value.write_ron(out);
                }
                out.push(')');
            }
            ValueKind::Tuple { name, items } => {
                if let Some(n) = name {
                    out.push_str(n);
                }
                out.push('(');
                for (i, v) in items.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    v.write_ron(out);
                }
                if items.len() == 1 && name.is_none() {
                    out.push(',');
                }
                out.push(')');
            }
            ValueKind::List(items) => {
                out.push('[');
                for (i, v) in items.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    v.write_ron(out);
                }
                out.push(']');
            }
            ValueKind::Map(entries) => {
                out.push('{');
                for (i, (k, v)) in entries.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    k.write_ron(out);
                    out.push(':');
                    v.write_ron(out);
                }
                out.push('}');
            }
        }
    }
}

/// Parses one RON value filling the whole text (comments and whitespace allowed around it).
pub fn parse(file: FileId, text: &str) -> Result<Value, Diagnostic> {
    let mut p = Parser { file, text, bytes: text.as_bytes(), pos: 0 };
    p.skip_trivia()?;
    let v = p.value()?;
    p.skip_trivia()?;
    if p.pos < p.bytes.len() {
        return Err(p.error_here("unexpected text after the end of the value", "remove it, or add a comma inside the enclosing brackets"));
    }
    Ok(v)
}

struct Parser<'a> {
    file: FileId,
    text: &'a str,
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Parser<'a> {
    fn span(&self, start: usize, end: usize) -> Span {
        Span { file: self.file, start: start as u32, end: end as u32 }
    }
    fn error_here(&self, message: &str, help: &str) -> Diagnostic {
        let end = (self.pos + 1).min(self.bytes.len()).max(self.pos);
        let mut d = Diagnostic::at(self.span(self.pos, end), format!("RON syntax: {message}"));
        if !help.is_empty() {
            d = d.with_help(help);
        }
        d
    }
    fn peek(&self) -> Option<u8> {
        self.bytes.get(self.pos).copied()
    }
    fn skip_trivia(&mut self) -> Result<(), Diagnostic> {
        loop {
            match self.peek() {
                Some(b' ' | b'\t' | b'\n' | b'\r') => self.pos += 1,
                Some(b'/') if self.bytes.get(self.pos + 1) == Some(&b'/') => {
                    while let Some(c) = self.peek() {
                        if c == b'\n' {
                            break;
                        }
                        self.pos += 1;
                    }
                }
                Some(b'/') if self.bytes.get(self.pos + 1) == Some(&b'*') => {
                    let start = self.pos;
                    self.pos += 2;
                    loop {
                        match self.peek() {
                            None => {
                                self.pos = start;
                                return Err(self.error_here("unterminated block comment", "close it with `*/`"));
                            }
                            Some(b'*') if self.bytes.get(self.pos + 1) == Some(&b'/') => {
                                self.pos += 2;
                                break;
                            }
                            Some(_) => self.pos += 1,
                        }
                    }
                }
                _ => return Ok(()),
            }
        }
    }
    fn expect(&mut self, c: u8, help: &str) -> Result<(), Diagnostic> {
        if self.peek() == Some(c) {
            self.pos += 1;
            Ok(())
        } else {
            Err(self.error_here(&format!("expected `{}`{}", c as char, self.found()), help))
        }
    }
    fn found(&self) -> String {
        match self.text[self.pos..].chars().next() {
            None => ", found the end of the file".to_string(),
            Some(c) => format!(", found `{c}`"),
        }
    }

    fn value(&mut self) -> Result<Value, Diagnostic> {
        let start = self.pos;
        match self.peek() {
            None => Err(self.error_here("expected a value, found the end of the file", "")),
            Some(b'"') => self.string(),
            Some(b'r') if matches!(self.bytes.get(self.pos + 1), Some(b'"' | b'#')) => self.raw_string(),
            Some(b'[') => {
                self.pos += 1;
                let items = self.sequence(b']')?;
                Ok(Value { kind: ValueKind::List(items), span: self.span(start, self.pos) })
            }
            Some(b'{') => self.map(),
            Some(b'(') => self.parens(None, start),
            Some(c) if c == b'-' || c == b'+' || c.is_ascii_digit() || c == b'.' => self.number(),
            Some(c) if c.is_ascii_alphabetic() || c == b'_' => {
                let name = self.ident();
                let ident_end = self.pos;
                match name.as_str() {
                    "true" => return Ok(Value { kind: ValueKind::Bool(true), span: self.span(start, ident_end) }),
                    "false" => return Ok(Value { kind: ValueKind::Bool(false), span: self.span(start, ident_end) }),
                    _ => {}
                }
                let save = self.pos;
                self.skip_trivia()?;
                if self.peek() == Some(b'(') {
                    if name == "Some" {
                        self.pos += 1;
                        self.skip_trivia()?;
                        let inner = self.value()?;
                        self.skip_trivia()?;
                        if self.peek() == Some(b',') {
                            self.pos += 1;
                            self.skip_trivia()?;
                        }
                        self.expect(b')', "`Some(..)` holds exactly one value")?;
                        return Ok(Value { kind: ValueKind::Some(Box::new(inner)), span: self.span(start, self.pos) });
                    }
                    return self.parens(Some(name), start);
                }
                self.pos = save;
                Ok(Value { kind: ValueKind::Ident(name), span: self.span(start, ident_end) })
            }
            Some(_) => Err(self.error_here(&format!("expected a value{}", self.found()), "values are strings, numbers, booleans, `(..)`, `[..]` or `{..}`")),
        }
    }

    fn ident(&mut self) -> String {
        let start = self.pos;
        while let Some(c) = self.peek() {
            if c.is_ascii_alphanumeric() || c == b'_' {
                self.pos += 1;
            } else {
                break;
            }
        }
        self.text[start..self.pos].to_string()
    }

    fn number(&mut self) -> Result<Value, Diagnostic> {
        let start = self.pos;
        if matches!(self.peek(), Some(b'-' | b'+')) {
            self.pos += 1;
        }
        // `-inf`, `+NaN`
        if self.peek().is_some_and(|c| c.is_ascii_alphabetic()) {
            let word = self.ident();
            if word != "inf" && word != "NaN" {
                self.pos = start;
                return Err(self.error_here("expected a number", ""));
            }
            return Ok(Value { kind: ValueKind::Number(self.text[start..self.pos].to_string()), span: self.span(start, self.pos) });
        }
        let mut digits = 0;
        while let Some(c) = self.peek() {
            if c.is_ascii_digit() || c == b'_' {
                digits += 1;
                self.pos += 1;
            } else if c == b'.' || c == b'e' || c == b'E' {
                self.pos += 1;
                if (c == b'e' || c == b'E') && matches!(self.peek(), Some(b'-' | b'+')) {
                    self.pos += 1;
                }
            } else {
                break;
            }
        }
        if digits == 0 {
            self.pos = start;
            return Err(self.error_here("expected a number", ""));
        }
        let text = &self.text[start..self.pos];
        if text.trim_start_matches(['-', '+']).replace('_', "").parse::<f64>().is_err() {
            return Err(Diagnostic::at(self.span(start, self.pos), format!("RON syntax: `{text}` is not a valid number")));
        }
        Ok(Value { kind: ValueKind::Number(text.to_string()), span: self.span(start, self.pos) })
    }

    fn string(&mut self) -> Result<Value, Diagnostic> {
        let start = self.pos;
        self.pos += 1;
        let mut value = String::new();
        loop {
            let Some(c) = self.text[self.pos..].chars().next() else {
                self.pos = start;
                return Err(self.error_here("unterminated string", "close it with `\"`"));
            };
            self.pos += c.len_utf8();
            match c {
                '"' => break,
                '\\' => {
                    let Some(e) = self.text[self.pos..].chars().next() else { continue };
                    self.pos += e.len_utf8();
                    match e {
                        'n' => value.push('\n'),
                        't' => value.push('\t'),
                        'r' => value.push('\r'),
                        '0' => value.push('\0'),
                        '\\' => value.push('\\'),
                        '"' => value.push('"'),
                        '\'' => value.push('\''),
                        'u' => {
                            // \u{XXXX}
                            let rest = &self.text[self.pos..];
                            let Some(close) = rest.find('}') else {
                                return Err(self.error_here("bad unicode escape", "write `\\u{XXXX}`"));
                            };
                            let hex = rest[1..close].to_string();
                            self.pos += close + 1;
                            match u32::from_str_radix(&hex, 16).ok().and_then(char::from_u32) {
                                Some(ch) => value.push(ch),
                                None => return Err(self.error_here("bad unicode escape", "write `\\u{XXXX}`")),
                            }
                        }
                        other => {
                            self.pos -= other.len_utf8() + 1;
                            return Err(self.error_here(&format!("unknown escape `\\{other}`"), "escape a backslash as `\\\\`"));
                        }
                    }
                }
                c => value.push(c),
            }
        }
        let raw = self.text[start..self.pos].to_string();
        Ok(Value { kind: ValueKind::Str { value, raw }, span: self.span(start, self.pos) })
    }

    fn raw_string(&mut self) -> Result<Value, Diagnostic> {
        let start = self.pos;
        self.pos += 1;
        let mut hashes = 0;
        while self.peek() == Some(b'#') {
            hashes += 1;
            self.pos += 1;
        }
        self.expect(b'"', "raw strings look like r\"..\" or r#\"..\"#")?;
        let terminator = format!("\"{}", "#".repeat(hashes));
        let Some(rel) = self.text[self.pos..].find(&terminator) else {
            self.pos = start;
            return Err(self.error_here("unterminated raw string", ""));
        };
        let value = self.text[self.pos..self.pos + rel].to_string();
        self.pos += rel + terminator.len();
        let raw = self.text[start..self.pos].to_string();
        Ok(Value { kind: ValueKind::Str { value, raw }, span: self.span(start, self.pos) })
    }

    fn sequence(&mut self, close: u8) -> Result<Vec<Value>, Diagnostic> {
        let mut items = Vec::new();
        loop {
            self.skip_trivia()?;
            if self.peek() == Some(close) {
                self.pos += 1;
                return Ok(items);
            }
            items.push(self.value()?);
            self.skip_trivia()?;
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(c) if c == close => {}
                _ => return Err(self.error_here(&format!("expected `,` or `{}`{}", close as char, self.found()), "separate items with commas")),
            }
        }
    }

    fn map(&mut self) -> Result<Value, Diagnostic> {
        let start = self.pos;
        self.pos += 1;
        let mut entries = Vec::new();
        loop {
            self.skip_trivia()?;
            if self.peek() == Some(b'}') {
                self.pos += 1;
                return Ok(Value { kind: ValueKind::Map(entries), span: self.span(start, self.pos) });
            }
            let key = self.value()?;
            self.skip_trivia()?;
            self.expect(b':', "map entries look like `key: value`")?;
            self.skip_trivia()?;
            let value = self.value()?;
            entries.push((key, value));
            self.skip_trivia()?;
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(b'}') => {}
                _ => return Err(self.error_here(&format!("expected `,` or `}}`{}", self.found()), "separate entries with commas")),
            }
        }
    }

    /// `( .. )` after an optional name: a struct when the first item is `ident:`, else a tuple.
    fn parens(&mut self, name: Option<String>, start: usize) -> Result<Value, Diagnostic> {
        self.expect(b'(', "")?;
        self.skip_trivia()?;
        if self.is_field_start() || self.peek() == Some(b')') {
            let mut fields = Vec::new();
            loop {
                self.skip_trivia()?;
                if self.peek() == Some(b')') {
                    self.pos += 1;
                    return Ok(Value { kind: ValueKind::Struct { name, fields }, span: self.span(start, self.pos) });
                }
                if !self.is_field_start() {
                    return Err(self.error_here(&format!("expected a field name{}", self.found()), "struct fields look like `name: value`"));
                }
                let name_start = self.pos;
                let field_name = self.ident();
                let name_span = self.span(name_start, self.pos);
                self.skip_trivia()?;
                self.expect(b':', "struct fields look like `name: value`")?;
                self.skip_trivia()?;
                let value = self.value()?;
                fields.push(Field { name: field_name, name_span, value });
                self.skip_trivia()?;
                match self.peek() {
                    Some(b',') => self.pos += 1,
                    Some(b')') => {}
                    _ => return Err(self.error_here(&format!("expected `,` or `)`{}", self.found()), "separate fields with commas")),
                }
            }
        }
        let items = self.sequence(b')')?;
        Ok(Value { kind: ValueKind::Tuple { name, items }, span: self.span(start, self.pos) })
    }

    fn is_field_start(&self) -> bool {
        let mut i = self.pos;
        if !self.bytes.get(i).is_some_and(|c| c.is_ascii_alphabetic() || *c == b'_') {
            return false;
        }
        while self.bytes.get(i).is_some_and(|c| c.is_ascii_alphanumeric() || *c == b'_') {
            i += 1;
        }
        while self.bytes.get(i).is_some_and(|c| c.is_ascii_whitespace()) {
            i += 1;
        }
        self.bytes.get(i) == Some(&b':')
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(text: &str) -> Value {
        parse(FileId(0), text).unwrap()
    }

    #[test]
    fn structs_maps_lists_and_scalars_round_trip_as_ron() {
        let v = p("( a: 1.5, b: \"x\\\"y\", c: [1, -2e3], d: {\"k\": Some(true)}, e: Auto, f: (1,), g: () ) // c");
        assert_eq!(v.to_ron(), "(a:1.5,b:\"x\\\"y\",c:[1,-2e3],d:{\"k\":Some(true)},e:Auto,f:(1,),g:())");
    }

    #[test]
    fn spans_point_at_field_values() {
        let text = "(kind: \"dbini\")";
        let v = p(text);
        let f = &v.fields().unwrap()[0];
        assert_eq!(&text[f.value.span.start as usize..f.value.span.end as usize], "\"dbini\"");
        assert_eq!(&text[f.name_span.start as usize..f.name_span.end as usize], "kind");
    }

    #[test]
    fn syntax_errors_point_at_the_problem() {
        let e = parse(FileId(0), "(a: 1 b: 2)").unwrap_err();
        assert_eq!(e.span.unwrap().start, 6);
        assert!(e.message.contains("expected `,` or `)`"), "{}", e.message);
    }
}
