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
        Some("sensors") => Ok(whiskerd::sensor::cli::sensors(&flag(&args, "--config")?)?),
        Some("calibrate") => {
            let out = args
                .iter()
                .position(|a| a == "--out")
                .and_then(|i| args.get(i + 1))
                .map(std::path::PathBuf::from);
            whiskerd::sensor::cli::calibrate(&flag(&args, "--config")?, out)?;
            Ok(())
        }
        Some("export") => export_cmd(&args[2..]),
        _ => anyhow::bail!(
            "usage: whiskerd check-config FILE | sensors --config FILE | calibrate --config FILE [--out FILE]"
        ),
    }
}

/// The value after `name` (e.g. `--config FILE`).
fn flag(args: &[String], name: &str) -> anyhow::Result<std::path::PathBuf> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(std::path::PathBuf::from)
        .with_context(|| format!("missing {name} FILE"))
}

/// `whiskerd export FILE.tlog --csv DIR`: one CSV per message type.
fn export_cmd(args: &[String]) -> anyhow::Result<()> {
    const USAGE: &str = "usage: whiskerd export FILE.tlog --csv DIR";
    let (input, dir) = match args {
        [input, flag, dir] if flag == "--csv" => (input, dir),
        [flag, dir, input] if flag == "--csv" => (input, dir),
        _ => anyhow::bail!(USAGE),
    };
    let s = whiskerd::record::export::run(std::path::Path::new(input), std::path::Path::new(dir))
        .with_context(|| format!("exporting {input}"))?;
    for (name, rows) in &s.rows {
        println!("{dir}/{name}.csv: {rows} rows");
    }
    let r = &s.read_stats;
    println!(
        "{input}: {} records; skipped: {} bad CRC, {} unknown id, {} undecodable, {} garbage bytes, {} truncated tail bytes; {} not exportable",
        r.records, r.bad_crc, r.unknown_id, r.undecodable, r.garbage_bytes, r.truncated_tail_bytes, s.skipped
    );
    Ok(())
}
