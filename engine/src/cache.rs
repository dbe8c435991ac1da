//! The content-addressed store: artifact blobs by digest, key records (what a node with a
//! given key produced), per-node run manifests (for `explain`), per-key locks, and gc.
//!
//! Layout under the cache directory:
//! - `blobs/ab/<digest>`: framed artifact blobs (magic, version, checksum).
//! - `keys/ab/<key>.ron`: [`KeyRecord`]; its mtime is "last used".
//! - `runs/<graph>/<node>.ron`: [`NodeManifest`] of the last run of that node in that graph.
//! - `locks/<key>.lock`: advisory file locks, so processes sharing a cache compute a key once.
//! - `tmp/`: files being written; every write is a write to `tmp/` then an atomic rename.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime};

use serde::{Deserialize, Serialize};

/// A blake3 digest (keys and artifact digests), shown as hex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Digest(pub [u8; 32]);

impl Digest {
    pub fn of(bytes: &[u8]) -> Self {
        Digest(*blake3::hash(bytes).as_bytes())
    }
    pub fn hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }
    pub fn short(&self) -> String {
        self.hex()[..12].to_string()
    }
    pub fn from_hex(s: &str) -> Option<Self> {
        if s.len() != 64 {
            return None;
        }
        let mut out = [0u8; 32];
        for (i, o) in out.iter_mut().enumerate() {
            *o = u8::from_str_radix(s.get(2 * i..2 * i + 2)?, 16).ok()?;
        }
        Some(Digest(out))
    }
}

impl Serialize for Digest {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.hex())
    }
}
impl<'de> Deserialize<'de> for Digest {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Digest::from_hex(&s).ok_or_else(|| serde::de::Error::custom("bad digest"))
    }
}

/// What a node with a given key produced.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct KeyRecord {
    pub kind: String,
    pub version: u32,
    /// port → (artifact type, digest)
    pub outputs: BTreeMap<String, (String, Digest)>,
    pub secs: f64,
}

/// What the last run of a node (in a given graph) was computed from: `explain` diffs it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct NodeManifest {
    pub kind: String,
    pub version: u32,
    pub key: Digest,
    pub params: String,
    pub inputs: BTreeMap<String, Digest>,
    pub files: BTreeMap<String, Digest>,
    pub salt: Digest,
}

#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    #[error("cache I/O on {path}: {source}")]
    Io { path: String, source: std::io::Error },
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> CacheError + '_ {
    move |source| CacheError::Io { path: path.display().to_string(), source }
}

/// The on-disk store.
pub struct Store {
    root: PathBuf,
    tmp_counter: AtomicU64,
    blob_reads: AtomicU64,
}

/// Totals for `econ cache stats`.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct CacheStats {
    pub n_blobs: u64,
    pub blob_bytes: u64,
    pub n_keys: u64,
    pub n_manifests: u64,
}

/// What `gc` removed.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct GcReport {
    pub removed_keys: u64,
    pub removed_blobs: u64,
    pub freed_bytes: u64,
}

/// A held per-key lock; released on drop.
pub struct KeyLock {
    _file: File,
}

impl Store {
    pub fn open(root: &Path) -> Result<Self, CacheError> {
        for sub in ["blobs", "keys", "runs", "locks", "tmp"] {
            let p = root.join(sub);
            fs::create_dir_all(&p).map_err(io_err(&p))?;
        }
        Ok(Store { root: root.to_path_buf(), tmp_counter: AtomicU64::new(0), blob_reads: AtomicU64::new(0) })
    }
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn blob_path(&self, digest: &Digest) -> PathBuf {
        let hex = digest.hex();
        self.root.join("blobs").join(&hex[..2]).join(hex)
    }
    fn key_path(&self, key: &Digest) -> PathBuf {
        let hex = key.hex();
        self.root.join("keys").join(&hex[..2]).join(format!("{hex}.ron"))
    }
    fn manifest_path(&self, graph: &str, node: &str) -> PathBuf {
        self.root.join("runs").join(sanitize(graph)).join(format!("{}.ron", sanitize(node)))
    }

    /// Writes `bytes` to `path` atomically (temporary file + rename).
    pub fn write_atomic(&self, path: &Path, bytes: &[u8]) -> Result<(), CacheError> {
        if let Some(dir) = path.parent() {
            fs::create_dir_all(dir).map_err(io_err(dir))?;
        }
        let n = self.tmp_counter.fetch_add(1, Ordering::Relaxed);
        let tmp = self.root.join("tmp").join(format!("{}-{}-{n}.tmp", std::process::id(), thread_tag()));
        {
            let mut f = File::create(&tmp).map_err(io_err(&tmp))?;
            f.write_all(bytes).map_err(io_err(&tmp))?;
            f.sync_data().map_err(io_err(&tmp))?;
        }
        fs::rename(&tmp, path).map_err(io_err(path))
    }

    pub fn has_blob(&self, digest: &Digest) -> bool {
        self.blob_path(digest).is_file()
    }
    pub fn put_blob(&self, digest: &Digest, blob: &[u8]) -> Result<(), CacheError> {
        let path = self.blob_path(digest);
        if path.is_file() {
            return Ok(());
        }
        self.write_atomic(&path, blob)
    }
    /// How many blobs this store has read (a fully cached run reads none but its exports).
    pub fn blob_reads(&self) -> u64 {
        self.blob_reads.load(Ordering::Relaxed)
    }
    pub fn read_blob(&self, digest: &Digest) -> Result<Vec<u8>, CacheError> {
        self.blob_reads.fetch_add(1, Ordering::Relaxed);
        let path = self.blob_path(digest);
        let mut bytes = Vec::new();
        File::open(&path).and_then(|mut f| f.read_to_end(&mut bytes)).map_err(io_err(&path))?;
        Ok(bytes)
    }
    /// Removes a blob found to be corrupt, so it is rewritten.
    pub fn drop_blob(&self, digest: &Digest) {
        let _ = fs::remove_file(self.blob_path(digest));
    }

    /// The record for `key`, if it exists and all its blobs are present. Touches it (last use).
    pub fn get_record(&self, key: &Digest) -> Option<KeyRecord> {
        let path = self.key_path(key);
        let text = fs::read_to_string(&path).ok()?;
        let record: KeyRecord = ron::from_str(&text).ok()?;
        if !record.outputs.values().all(|(_, d)| self.has_blob(d)) {
            return None;
        }
        if let Ok(f) = File::options().append(true).open(&path) {
            let _ = f.set_modified(SystemTime::now());
        }
        Some(record)
    }
    pub fn put_record(&self, key: &Digest, record: &KeyRecord) -> Result<(), CacheError> {
        let text = ron::ser::to_string_pretty(record, ron::ser::PrettyConfig::default()).expect("record serializes");
        self.write_atomic(&self.key_path(key), text.as_bytes())
    }
    pub fn remove_record(&self, key: &Digest) {
        let _ = fs::remove_file(self.key_path(key));
    }

    pub fn get_manifest(&self, graph: &str, node: &str) -> Option<NodeManifest> {
        ron::from_str(&fs::read_to_string(self.manifest_path(graph, node)).ok()?).ok()
    }
    pub fn put_manifest(&self, graph: &str, node: &str, manifest: &NodeManifest) -> Result<(), CacheError> {
        let text = ron::ser::to_string_pretty(manifest, ron::ser::PrettyConfig::default()).expect("manifest serializes");
        self.write_atomic(&self.manifest_path(graph, node), text.as_bytes())
    }

    /// Blocks until this process holds the lock for `key` (across processes, and across
    /// threads of this process).
    pub fn lock_key(&self, key: &Digest) -> Result<KeyLock, CacheError> {
        let path = self.root.join("locks").join(format!("{}.lock", key.hex()));
        let file = File::options().create(true).truncate(false).write(true).open(&path).map_err(io_err(&path))?;
        file.lock().map_err(io_err(&path))?;
        Ok(KeyLock { _file: file })
    }

    pub fn stats(&self) -> CacheStats {
        let mut s = CacheStats::default();
        for (_, len, _) in walk_files(&self.root.join("blobs")) {
            s.n_blobs += 1;
            s.blob_bytes += len;
        }
        s.n_keys = walk_files(&self.root.join("keys")).len() as u64;
        s.n_manifests = walk_files(&self.root.join("runs")).len() as u64;
        s
    }

    /// Removes key records unused for longer than `max_age`, then, oldest first, records
    /// until the blobs fit in `max_bytes`; then every blob no remaining record or manifest
    /// refers to. Records used by recent runs are kept by the age rule.
    pub fn gc(&self, max_age: Option<Duration>, max_bytes: Option<u64>) -> GcReport {
        let mut report = GcReport::default();
        let now = SystemTime::now();
        let mut records: Vec<(PathBuf, SystemTime, KeyRecord)> = walk_files(&self.root.join("keys"))
            .into_iter()
            .filter_map(|(p, _, mtime)| {
                let r: KeyRecord = ron::from_str(&fs::read_to_string(&p).ok()?).ok()?;
                Some((p, mtime, r))
            })
            .collect();
        records.sort_by_key(|(_, mtime, _)| *mtime);
        let blob_sizes: BTreeMap<String, u64> = walk_files(&self.root.join("blobs"))
            .into_iter()
            .map(|(p, len, _)| (p.file_name().unwrap().to_string_lossy().into_owned(), len))
            .collect();
        let mut keep = vec![true; records.len()];
        if let Some(age) = max_age {
            for (i, (_, mtime, _)) in records.iter().enumerate() {
                if now.duration_since(*mtime).unwrap_or_default() > age {
                    keep[i] = false;
                }
            }
        }
        if let Some(limit) = max_bytes {
            let live_bytes = |keep: &[bool]| -> u64 {
                let mut live = BTreeMap::new();
                for (i, (_, _, r)) in records.iter().enumerate() {
                    if keep[i] {
                        for (_, d) in r.outputs.values() {
                            live.insert(d.hex(), blob_sizes.get(&d.hex()).copied().unwrap_or(0));
                        }
                    }
                }
                live.values().sum()
            };
            let mut i = 0;
            while i < records.len() && live_bytes(&keep) > limit {
                keep[i] = false;
                i += 1;
            }
        }
        let mut live = std::collections::BTreeSet::new();
        for (i, (path, _, r)) in records.iter().enumerate() {
            if keep[i] {
                live.extend(r.outputs.values().map(|(_, d)| d.hex()));
            } else if fs::remove_file(path).is_ok() {
                report.removed_keys += 1;
            }
        }
        for (path, len, _) in walk_files(&self.root.join("blobs")) {
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            if !live.contains(&name) && fs::remove_file(&path).is_ok() {
                report.removed_blobs += 1;
                report.freed_bytes += len;
            }
        }
        // Leftovers of killed writers.
        for (path, _, mtime) in walk_files(&self.root.join("tmp")) {
            if now.duration_since(mtime).unwrap_or_default() > Duration::from_secs(3600) {
                let _ = fs::remove_file(path);
            }
        }
        report
    }

    /// Removes everything in the cache.
    pub fn clear(&self) -> Result<(), CacheError> {
        for sub in ["blobs", "keys", "runs", "locks", "tmp"] {
            let p = self.root.join(sub);
            if p.exists() {
                fs::remove_dir_all(&p).map_err(io_err(&p))?;
            }
            fs::create_dir_all(&p).map_err(io_err(&p))?;
        }
        Ok(())
    }
}

fn thread_tag() -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    std::thread::current().id().hash(&mut h);
    h.finish()
}

fn sanitize(name: &str) -> String {
    name.chars().map(|c| if c.is_alphanumeric() || "-_.".contains(c) { c } else { '_' }).collect()
}

fn walk_files(dir: &Path) -> Vec<(PathBuf, u64, SystemTime)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = fs::read_dir(&d) else { continue };
        for e in entries.flatten() {
            let Ok(meta) = e.metadata() else { continue };
            if meta.is_dir() {
                stack.push(e.path());
            } else {
                out.push((e.path(), meta.len(), meta.modified().unwrap_or(SystemTime::UNIX_EPOCH)));
            }
        }
    }
    out.sort();
    out
}
