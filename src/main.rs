//! The `whiskerd` command line.

use anyhow::Context;

/// Every subcommand with its options (`whiskerd --help`, and the error for a bad command).
const USAGE: &str = "usage: whiskerd run --config FILE | replay FILE.tlog... [--config FILE] [--out FILE] [--csv FILE] [--window S] [--compare-lstm MODEL]\n       \
             | train FILE.tlog... --out MODEL.safetensors [--val FILE.tlog...] [--config FILE] [--epochs N] [--lr X] [--seq N] [--batch N] [--seed S]\n       \
             | ablate FILE.tlog... [--config FILE] [--no-ground-zero]\n       \
             | sysid drag|whiskers|thrust FILE.tlog... [--config FILE] [--write-config OUT] [--thrust-scale S]\n       \
             | export FILE.tlog --csv DIR | check-config FILE | sensors --config FILE | calibrate --config FILE [--out FILE]\n       \
             | configure --from-autopilot URL --out FILE [--base FILE] [--mass KG] [--timeout S]\n       \
             | --version";

/// `whiskerd --help` prints [`USAGE`]; errors print their cause chain ([`whiskerd::cli`]).
fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().collect();
    whiskerd::cli::main("whiskerd", USAGE, args.get(1..).unwrap_or(&[]), || {
        run(&args)
    })
}

/// The command named by `args[1]`.
fn run(args: &[String]) -> anyhow::Result<()> {
    match args.get(1).map(String::as_str) {
        Some("--version" | "-V") => {
            println!("whiskerd {}", env!("CARGO_PKG_VERSION"));
            Ok(())
        }
        Some("check-config") => {
            let path = args.get(2).context("usage: whiskerd check-config FILE")?;
            let cfg = whiskerd::config::Config::load(path)?;
            // The signing key, as `run` reads it (run this as the daemon's user).
            whiskerd::daemon::run::signing_key(&cfg)?;
            println!(
                "{path}: ok ({} rotors, {} whiskers, mass {} kg)",
                cfg.rotors.len(),
                cfg.whiskers.len(),
                cfg.vehicle.mass
            );
            Ok(())
        }
        Some("sensors") => Ok(whiskerd::sensor::cli::sensors(&flag(args, "--config")?)?),
        Some("calibrate") => {
            let out = args
                .iter()
                .position(|a| a == "--out")
                .and_then(|i| args.get(i + 1))
                .map(std::path::PathBuf::from);
            whiskerd::sensor::cli::calibrate(&flag(args, "--config")?, out)?;
            Ok(())
        }
        Some("export") => export_cmd(&args[2..]),
        Some("run") => run_cmd(&args[2..]),
        Some("replay") => replay_cmd(&args[2..]),
        Some("train") => train_cmd(&args[2..]),
        Some("ablate") => ablate_cmd(&args[2..]),
        Some("sysid") => sysid_cmd(&args[2..]),
        Some("configure") => configure_cmd(&args[2..]),
        _ => anyhow::bail!("{USAGE}"),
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

/// `whiskerd configure --from-autopilot URL --out FILE [--base FILE] [--mass KG]
/// [--timeout S]`: a starting vehicle configuration from the autopilot's parameters.
fn configure_cmd(args: &[String]) -> anyhow::Result<()> {
    const USAGE: &str = "usage: whiskerd configure --from-autopilot URL --out FILE [--base FILE] [--mass KG] [--timeout S]";
    let value = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .map(|i| {
                args.get(i + 1)
                    .with_context(|| format!("{name} needs a value\n{USAGE}"))
            })
            .transpose()
    };
    for a in args.iter().filter(|a| a.starts_with("--")) {
        if !["--from-autopilot", "--out", "--base", "--mass", "--timeout"].contains(&a.as_str()) {
            anyhow::bail!("unknown option {a}\n{USAGE}");
        }
    }
    let url = value("--from-autopilot")?.context(USAGE)?;
    let out = value("--out")?.context(USAGE)?;
    let (base, base_name) = match value("--base")? {
        Some(p) => (whiskerd::config::Config::load(p)?, p.clone()),
        None => (
            whiskerd::config::Config::from_toml_str(
                include_str!("../config/hexarotor.toml"),
                "config/hexarotor.toml",
            )?,
            "the shipped config/hexarotor.toml".to_string(),
        ),
    };
    let mass = value("--mass")?
        .map(|m| {
            m.parse::<f64>()
                .with_context(|| format!("--mass {m}: not a number"))
        })
        .transpose()?;
    if let Some(m) = mass {
        anyhow::ensure!(m.is_finite() && m > 0.0, "--mass must be > 0 kg");
    }
    let timeout = value("--timeout")?
        .map(|s| {
            s.parse::<f64>()
                .with_context(|| format!("--timeout {s}: not a number"))
        })
        .transpose()?
        .unwrap_or(30.0);
    anyhow::ensure!(
        timeout.is_finite() && timeout > 0.0,
        "--timeout must be > 0 s"
    );
    init_logging();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let params = rt
        .block_on(whiskerd::airframe::read_params(
            url,
            std::time::Duration::from_secs_f64(timeout),
        ))
        .with_context(|| format!("reading the autopilot's parameters from {url}"))?;
    let af = whiskerd::airframe::Airframe::from_params(&params)
        .context("the autopilot's parameters do not describe a multirotor")?;
    let text = whiskerd::airframe::starting_config(&af, &base, &base_name, url, mass)?;
    std::fs::write(out, &text).with_context(|| format!("writing {out}"))?;
    println!(
        "{out}: {} ({} rotors, PWM {}-{} us, thrust_model_factor {}); {} parameters read, {} missing",
        af.frame,
        af.rotors.len(),
        af.rotors[0].pwm_range.map_or(0.0, |r| r.0),
        af.rotors[0].pwm_range.map_or(0.0, |r| r.1),
        af.thrust_model_factor.map_or("nominal".into(), |f| f.to_string()),
        params.values.len(),
        params.missing.len()
    );
    for n in &af.notes {
        println!("note: {n}");
    }
    Ok(())
}

/// Logs to stderr, filtered by `RUST_LOG` (default `info`).
fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// `whiskerd run --config FILE`: the live daemon until SIGINT or SIGTERM.
fn run_cmd(args: &[String]) -> anyhow::Result<()> {
    use whiskerd::config::WhiskerSource;
    init_logging();
    let path = flag(args, "--config")?;
    let cfg = whiskerd::config::Config::load(&path)?;
    let mut ctx = whiskerd::daemon::RunContext::new(Some(path.clone()));
    ctx.notifier = whiskerd::daemon::notify::Notifier::from_env().unwrap_or_else(|e| {
        tracing::warn!(error = %whiskerd::cli::chain(&e), "service notification disabled");
        whiskerd::daemon::notify::Notifier::disabled()
    });
    ctx.offsets = whiskerd::sensor::cli::load_offsets(&cfg, &path)?;
    if cfg.daemon.whisker_source == WhiskerSource::I2c {
        let sampler =
            whiskerd::sensor::cli::linux_sampler(&cfg, &ctx.offsets, ctx.clock.timebase())?;
        ctx.sampler = Some(sampler.spawn(64).context("starting the whisker sampler")?);
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let summary = rt.block_on(whiskerd::daemon::run(cfg, ctx, shutdown_signal()))?;
    eprintln!(
        "whiskerd: {} estimates, {} messages published, {} records in {:?}",
        summary.pipeline.estimates, summary.published, summary.records, summary.recording
    );
    Ok(())
}

/// Completes on SIGINT or SIGTERM.
async fn shutdown_signal() {
    use tokio::signal::unix::{signal, SignalKind};
    match signal(SignalKind::terminate()) {
        Ok(mut term) => {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
        }
        Err(e) => {
            tracing::warn!(error = %e, "no SIGTERM handler: Ctrl-C only");
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

/// `whiskerd replay FILE.tlog... [--config FILE] [--out FILE] [--csv FILE] [--window S]`.
fn replay_cmd(args: &[String]) -> anyhow::Result<()> {
    init_logging();
    let mut files = Vec::new();
    let mut config = std::path::PathBuf::from(DEFAULT_CONFIG);
    let mut opts = whiskerd::replay::ReplayOptions::default();
    let mut compare = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || {
            it.next()
                .map(std::path::PathBuf::from)
                .with_context(|| format!("{a} needs a value"))
        };
        match a.as_str() {
            "--config" => config = value()?,
            "--out" => opts.out = Some(value()?),
            "--csv" => opts.csv = Some(value()?),
            "--compare-lstm" => compare = Some(value()?),
            "--window" => {
                let v = value()?;
                let s: f64 = v
                    .to_string_lossy()
                    .parse()
                    .ok()
                    .filter(|s: &f64| s.is_finite() && *s > 0.0)
                    .with_context(|| {
                        format!("--window {}: not a positive number of seconds", v.display())
                    })?;
                opts.window_s = Some(s);
            }
            f if f.starts_with("--") => anyhow::bail!("replay: unknown option {f}"),
            f => files.push(std::path::PathBuf::from(f)),
        }
    }
    anyhow::ensure!(!files.is_empty(), "usage: whiskerd replay FILE.tlog... [--config FILE] [--out FILE] [--csv FILE] [--window S]");
    let cfg = whiskerd::config::Config::load(&config)?;
    let offsets = whiskerd::sensor::cli::load_offsets(&cfg, &config)?;
    if let Some(model) = compare {
        // Table I: the model-based filter, the LSTM-fed filter and the network alone.
        let records = whiskerd::replay::read_files(&files)?;
        let t = whiskerd::replay::table1(&cfg, &offsets, &records, &model)?;
        let name: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
        print!("{}", whiskerd::replay::format_table1(&t, &name.join(" ")));
        return Ok(());
    }
    print!(
        "{}",
        whiskerd::replay::command(&cfg, &offsets, &files, &opts)?
    );
    Ok(())
}

/// `whiskerd train FILE.tlog... --out MODEL [--val FILE.tlog...] [--config FILE] [--epochs N]
/// [--lr X] [--seq N] [--batch N] [--seed S]`: files after `--val` are validation flights.
fn train_cmd(args: &[String]) -> anyhow::Result<()> {
    const USAGE: &str = "usage: whiskerd train FILE.tlog... --out MODEL.safetensors [--val FILE.tlog...] [--config FILE] [--epochs N] [--lr X] [--seq N] [--batch N] [--seed S]";
    init_logging();
    let mut c = whiskerd::train::TrainCommand::default();
    let mut config = std::path::PathBuf::from(DEFAULT_CONFIG);
    let mut out = None;
    let mut to_val = false;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || {
            it.next()
                .with_context(|| format!("{a} needs a value\n{USAGE}"))
        };
        fn num<T: std::str::FromStr>(flag: &str, v: &str) -> anyhow::Result<T> {
            v.parse()
                .ok()
                .with_context(|| format!("{flag} {v}: not a valid number"))
        }
        match a.as_str() {
            "--out" => out = Some(std::path::PathBuf::from(value()?)),
            "--config" => config = value()?.into(),
            "--epochs" => c.opts.epochs = num(a, value()?)?,
            "--lr" => c.opts.lr = num(a, value()?)?,
            "--seq" => c.opts.seq_len = num(a, value()?)?,
            "--batch" => c.opts.batch_size = num(a, value()?)?,
            "--seed" => c.opts.seed = num(a, value()?)?,
            "--val" => to_val = true,
            f if f.starts_with("--") => anyhow::bail!("train: unknown option {f}\n{USAGE}"),
            f if to_val => c.val.push(f.into()),
            f => c.files.push(f.into()),
        }
    }
    c.out = out.context(USAGE)?;
    c.progress_line = std::io::IsTerminal::is_terminal(&std::io::stderr());
    anyhow::ensure!(!c.files.is_empty(), USAGE);
    let cfg = whiskerd::config::Config::load(&config)?;
    let offsets = whiskerd::sensor::cli::load_offsets(&cfg, &config)?;
    let summary = whiskerd::train::command(&cfg, &offsets, &c, &mut std::io::stderr())?;
    print!("{summary}");
    Ok(())
}

/// `whiskerd ablate FILE.tlog... [--config FILE] [--no-ground-zero]`: the issue-7
/// ablation table (whisker offsets zeroed on the ground before take-off by the pipeline
/// unless `--no-ground-zero`: then only the configuration's calibration file).
fn ablate_cmd(args: &[String]) -> anyhow::Result<()> {
    // The replays' contact and reset messages are per variant: warnings only by default.
    if std::env::var_os("RUST_LOG").is_none() {
        std::env::set_var("RUST_LOG", "warn");
    }
    init_logging();
    let mut files = Vec::new();
    let mut config = std::path::PathBuf::from(DEFAULT_CONFIG);
    let opts = whiskerd::replay::ablation::AblationOptions::default();
    let mut ground_zero = true;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--config" => config = it.next().context("--config needs a value")?.into(),
            "--no-ground-zero" => ground_zero = false,
            f if f.starts_with("--") => anyhow::bail!("ablate: unknown option {f}"),
            f => files.push(std::path::PathBuf::from(f)),
        }
    }
    anyhow::ensure!(
        !files.is_empty(),
        "usage: whiskerd ablate FILE.tlog... [--config FILE] [--no-ground-zero]"
    );
    let mut cfg = whiskerd::config::Config::load(&config)?;
    if !ground_zero {
        cfg.daemon.ground_zero_s = 0.0;
    }
    let offsets = whiskerd::sensor::cli::load_offsets(&cfg, &config)?;
    print!(
        "{}",
        whiskerd::replay::ablation::command(&cfg, &offsets, &files, &opts)?
    );
    Ok(())
}

/// `whiskerd sysid drag|whiskers|thrust FILE.tlog... [--config FILE] [--write-config OUT]
/// [--thrust-scale S]`: identification on recordings, one flight per file.
fn sysid_cmd(args: &[String]) -> anyhow::Result<()> {
    const USAGE: &str = "usage: whiskerd sysid drag|whiskers|thrust FILE.tlog... [--config FILE] [--write-config OUT] [--thrust-scale S]";
    init_logging();
    let kind: whiskerd::sysid::command::SysidKind = args
        .first()
        .context(USAGE)?
        .parse()
        .map_err(|e: String| anyhow::anyhow!("{e}\n{USAGE}"))?;
    let mut files = Vec::new();
    let mut config = std::path::PathBuf::from(DEFAULT_CONFIG);
    let mut opts = whiskerd::sysid::command::SysidOptions::default();
    let mut it = args[1..].iter();
    while let Some(a) = it.next() {
        let mut value = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--config" => config = value()?.into(),
            "--write-config" => opts.write_config = Some(value()?.into()),
            "--thrust-scale" => {
                let v = value()?;
                let s: f64 = v
                    .parse()
                    .ok()
                    .filter(|s: &f64| s.is_finite() && *s > 0.0)
                    .with_context(|| format!("--thrust-scale {v}: not a positive number"))?;
                opts.thrust_scale = Some(s);
            }
            f if f.starts_with("--") => anyhow::bail!("sysid: unknown option {f}\n{USAGE}"),
            f => files.push(std::path::PathBuf::from(f)),
        }
    }
    anyhow::ensure!(!files.is_empty(), USAGE);
    let cfg = whiskerd::config::Config::load(&config)?;
    let offsets = whiskerd::sensor::cli::load_offsets(&cfg, &config)?;
    let (_, text) = whiskerd::sysid::command::run(kind, &cfg, &config, &offsets, &files, &opts)?;
    print!("{text}");
    Ok(())
}

/// The configuration `replay` uses without `--config`.
const DEFAULT_CONFIG: &str = "config/hexarotor.toml";
