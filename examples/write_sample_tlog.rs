//! Writes the sample `.tlog` of the ground-station conformance test
//! (`tests/gcs/test_tlog.py`, which decodes it with pymavlink and the project's XML).
//!
//! Usage: `cargo run --example write_sample_tlog -- OUT.tlog`

#[path = "../tests/gcs/sample.rs"]
mod sample;

fn main() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .ok_or_else(|| anyhow::anyhow!("usage: write_sample_tlog OUT.tlog"))?;
    let s = sample::write(std::path::Path::new(&out))?;
    println!("{out}: {} records, {} bytes", s.records, s.bytes);
    Ok(())
}
