//! The `econ` command line: runs, explains and sweeps graph files.

mod builtin;

fn main() -> anyhow::Result<()> {
    let registry = builtin::registry()?;
    for kind in registry.kinds() {
        println!("{kind}");
    }
    Ok(())
}
