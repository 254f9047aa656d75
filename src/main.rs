//! The `whiskerd` command line.

use anyhow::Context;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("check-config") => {
            let path = args.get(2).context("usage: whiskerd check-config FILE")?;
            let cfg = whiskerd::config::Config::load(path)?;
            println!(
                "{path}: ok ({} rotors, {} whiskers, mass {} kg)",
                cfg.rotors.len(),
                cfg.whiskers.len(),
                cfg.vehicle.mass
            );
            Ok(())
        }
        _ => anyhow::bail!("usage: whiskerd check-config FILE"),
    }
}
