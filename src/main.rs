//! The `whiskerd` command line.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use whiskerd::cli::{at_least_one, positive, CompletionsArgs};

/// The configuration the offline commands use without `--config`.
const DEFAULT_CONFIG: &str = "config/hexarotor.toml";

/// Wind, drag and interaction-force estimation for multirotors with whisker airflow sensors.
///
/// `whiskerd run` is the daemon on the companion computer: it reads the autopilot's
/// MAVLink streams and the whiskers, runs the estimator and publishes the estimates.
/// The other commands bring the sensors up, set up and identify a vehicle, and replay,
/// export or learn from recorded flights.
#[derive(Debug, Parser)]
#[command(
    name = "whiskerd",
    version,
    propagate_version = true,
    max_term_width = 100
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the daemon until SIGINT or SIGTERM: read the autopilot and the whiskers,
    /// estimate, publish and record.
    Run(ConfigArgs),
    /// Replay recorded flights through the estimator: the estimates as .tlog and CSV, the
    /// error against the recorded truth.
    Replay(ReplayArgs),
    /// Train the LSTM airflow model on recorded flights (saved as safetensors).
    Train(TrainArgs),
    /// Replay recorded flights once per estimator variant (the paper's model, each
    /// extension alone, all of them) and tabulate the errors per flight phase.
    Ablate(AblateArgs),
    /// Identify drag, whisker or thrust coefficients from recorded flights.
    Sysid(SysidArgs),
    /// Draw the time series of a recording or of a replay's CSV as PNG figures: wind,
    /// airflow, drag and touch with 1-sigma, thrust scale, health bits, input rates.
    Plot(PlotArgs),
    /// Export a recording as one CSV file per MAVLink message type.
    Export(ExportArgs),
    /// Check a configuration file and print what it describes.
    CheckConfig(CheckConfigArgs),
    /// Read the whiskers on the I2C bus and show their readings live, until Ctrl-C.
    Sensors(ConfigArgs),
    /// Calibrate the whiskers' zero offsets (vehicle still, rods at rest) and write them.
    Calibrate(CalibrateArgs),
    /// Write a starting vehicle configuration from the autopilot's parameters.
    Configure(ConfigureArgs),
    /// Print a shell completion script (e.g. `whiskerd completions bash`).
    Completions(CompletionsArgs),
}

/// A command that needs the vehicle's configuration.
#[derive(Debug, Args)]
struct ConfigArgs {
    /// Vehicle and daemon configuration (TOML).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
}

/// The configuration of an offline command (with a default).
#[derive(Debug, Args)]
struct OptionalConfig {
    /// Vehicle and daemon configuration (TOML) of the recorded vehicle.
    #[arg(long, value_name = "FILE", default_value = DEFAULT_CONFIG)]
    config: PathBuf,
}

#[derive(Debug, Args)]
struct ReplayArgs {
    /// Recordings to replay, in order, as one flight per file.
    #[arg(value_name = "FILE.tlog", required = true)]
    files: Vec<PathBuf>,
    #[command(flatten)]
    config: OptionalConfig,
    /// Estimates as a .tlog [default: the first input with `.replay.tlog`].
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Estimates as CSV [default: the estimates' .tlog path with `.csv`].
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Also the RMSE per window of this length [s] [default: the whole run only].
    #[arg(long, value_name = "S", value_parser = positive, allow_negative_numbers = true)]
    window: Option<f64>,
    /// Instead, compare the model-based filter, the filter fed by this LSTM model and the
    /// network alone (the paper's Table I).
    #[arg(long, value_name = "MODEL")]
    compare_lstm: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct TrainArgs {
    /// Training flights.
    #[arg(value_name = "FILE.tlog", required = true)]
    files: Vec<PathBuf>,
    /// Where to save the trained model (safetensors).
    #[arg(long, value_name = "MODEL.safetensors")]
    out: PathBuf,
    /// Validation flights (the RMSE per epoch is reported on them).
    #[arg(long, value_name = "FILE.tlog", num_args = 1..)]
    val: Vec<PathBuf>,
    #[command(flatten)]
    config: OptionalConfig,
    /// Training epochs.
    #[arg(long, value_name = "N", value_parser = at_least_one, allow_negative_numbers = true, default_value_t = whiskerd::train::TrainOptions::default().epochs)]
    epochs: usize,
    /// Adam learning rate.
    #[arg(long, value_name = "X", value_parser = positive, allow_negative_numbers = true, default_value_t = whiskerd::train::TrainOptions::default().lr)]
    lr: f64,
    /// Window length [samples at 50 Hz].
    #[arg(long, value_name = "N", value_parser = at_least_one, allow_negative_numbers = true, default_value_t = whiskerd::train::TrainOptions::default().seq_len)]
    seq: usize,
    /// Minibatch size [windows].
    #[arg(long, value_name = "N", value_parser = at_least_one, allow_negative_numbers = true, default_value_t = whiskerd::train::TrainOptions::default().batch_size)]
    batch: usize,
    /// Seed of the initialisation and the shuffling.
    #[arg(long, value_name = "N", default_value_t = whiskerd::train::TrainOptions::default().seed)]
    seed: u64,
}

#[derive(Debug, Args)]
struct AblateArgs {
    /// Recordings, one table each.
    #[arg(value_name = "FILE.tlog", required = true)]
    files: Vec<PathBuf>,
    #[command(flatten)]
    config: OptionalConfig,
    /// Do not zero the whisker offsets on the ground before take-off: use the
    /// configuration's calibration file only.
    #[arg(long)]
    no_ground_zero: bool,
}

#[derive(Debug, Args)]
struct SysidArgs {
    /// What to identify.
    #[arg(value_enum)]
    kind: whiskerd::sysid::command::SysidKind,
    /// Recordings, one flight per file.
    #[arg(value_name = "FILE.tlog", required = true)]
    files: Vec<PathBuf>,
    #[command(flatten)]
    config: OptionalConfig,
    /// Write a copy of the configuration with the identified values here.
    #[arg(long, value_name = "FILE")]
    write_config: Option<PathBuf>,
    /// Thrust scale (dimensionless) for the whisker fit's wash term [default: identified
    /// from the same flights' hover segments].
    #[arg(long, value_name = "S", value_parser = positive, allow_negative_numbers = true)]
    thrust_scale: Option<f64>,
}

#[derive(Debug, Args)]
struct PlotArgs {
    /// A recording (replayed with the configuration) or the estimate CSV of `whiskerd
    /// replay` (plotted as it is).
    #[arg(value_name = "FLIGHT.tlog|ESTIMATES.csv")]
    input: PathBuf,
    /// Directory for the PNG files (created if missing; files of the same names replaced).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    #[command(flatten)]
    config: OptionalConfig,
}

#[derive(Debug, Args)]
struct ExportArgs {
    /// The recording.
    #[arg(value_name = "FILE.tlog")]
    input: PathBuf,
    /// Directory for the CSV files (created if missing).
    #[arg(long, value_name = "DIR")]
    csv: PathBuf,
}

#[derive(Debug, Args)]
struct CheckConfigArgs {
    /// The configuration file (TOML).
    #[arg(value_name = "FILE", required_unless_present = "config")]
    file: Option<PathBuf>,
    /// The configuration file, as the other commands name it.
    #[arg(long, value_name = "FILE", conflicts_with = "file")]
    config: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct CalibrateArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Where to write the offsets [default: the configuration's `sensors.calibration_file`].
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
}

#[derive(Debug, Args)]
struct ConfigureArgs {
    /// The autopilot's MAVLink endpoint, e.g. `udpin:0.0.0.0:14540`, `tcpout:HOST:5760`,
    /// `serial:/dev/ttyAMA0:921600`.
    #[arg(long, value_name = "URL")]
    from_autopilot: String,
    /// Where to write the configuration.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Configuration for what the autopilot does not know (mass, inertia, drag, whiskers,
    /// filter tuning) [default: the shipped config/hexarotor.toml].
    #[arg(long, value_name = "FILE")]
    base: Option<PathBuf>,
    /// The vehicle's mass [kg] [default: the base configuration's].
    #[arg(long, value_name = "KG", value_parser = positive, allow_negative_numbers = true)]
    mass: Option<f64>,
    /// Centre-to-hub distance of the rotors [m], for autopilots that give only their
    /// directions (ArduPilot) [default: the base configuration's].
    #[arg(long, value_name = "M", value_parser = positive, allow_negative_numbers = true)]
    arm_length: Option<f64>,
    /// How long to wait for the autopilot's parameters [s].
    #[arg(
        long,
        value_name = "S",
        value_parser = positive,
        allow_negative_numbers = true,
        default_value_t = 30.0
    )]
    timeout: f64,
}

/// Errors print their cause chain, usage errors exit with 2 ([`whiskerd::cli`]).
fn main() -> std::process::ExitCode {
    whiskerd::cli::main("whiskerd", |cli: Cli| run(cli.command))
}

/// Runs one command.
fn run(command: Command) -> anyhow::Result<()> {
    if !matches!(command, Command::Run(_)) {
        whiskerd::cli::default_sigpipe();
    }
    match command {
        Command::Run(a) => run_cmd(a.config),
        Command::Replay(a) => replay_cmd(a),
        Command::Train(a) => train_cmd(a),
        Command::Ablate(a) => ablate_cmd(a),
        Command::Sysid(a) => sysid_cmd(a),
        Command::Plot(a) => plot_cmd(a),
        Command::Export(a) => export_cmd(&a.input, &a.csv),
        Command::CheckConfig(a) => {
            let Some(path) = a.file.or(a.config) else {
                anyhow::bail!("check-config: no configuration file given");
            };
            let cfg = whiskerd::config::Config::load(&path)?;
            // The signing key, as `run` reads it (run this as the daemon's user).
            whiskerd::daemon::run::signing_key(&cfg)?;
            println!(
                "{}: ok ({} rotors, {} whiskers, mass {} kg)",
                path.display(),
                cfg.rotors.len(),
                cfg.whiskers.len(),
                cfg.vehicle.mass
            );
            Ok(())
        }
        Command::Sensors(a) => Ok(whiskerd::sensor::cli::sensors(&a.config)?),
        Command::Calibrate(a) => {
            whiskerd::sensor::cli::calibrate(&a.config.config, a.out)?;
            Ok(())
        }
        Command::Configure(a) => configure_cmd(a),
        Command::Completions(a) => a
            .write::<Cli>("whiskerd", &mut std::io::stdout())
            .context("writing the completion script"),
    }
}

/// `whiskerd plot`: the figures of one flight.
#[cfg(feature = "plot")]
fn plot_cmd(a: PlotArgs) -> anyhow::Result<()> {
    // The replay's contact and ground-zero messages are not what the figures are for.
    if std::env::var_os("RUST_LOG").is_none() {
        std::env::set_var("RUST_LOG", "warn");
    }
    init_logging();
    let config = a.config.config;
    let cfg = whiskerd::config::Config::load(&config)?;
    let offsets = whiskerd::sensor::cli::load_offsets(&cfg, &config)?;
    let s = whiskerd::plot::flight::command(&a.input, &a.out, &cfg, &offsets)
        .with_context(|| format!("plotting {}", a.input.display()))?;
    for f in &s.files {
        println!("{}", f.display());
    }
    println!(
        "{}: {} estimates plotted{}{}",
        a.input.display(),
        s.estimates,
        if s.truth { ", truth overlaid" } else { "" },
        match s.reproduces_recording {
            Some(true) => "; the replay reproduces the recorded estimates",
            Some(false) => {
                "; the replay differs from the recorded estimates (another configuration?)"
            }
            None => "",
        }
    );
    Ok(())
}

/// `whiskerd plot` in a build without the `plot` feature.
#[cfg(not(feature = "plot"))]
fn plot_cmd(_: PlotArgs) -> anyhow::Result<()> {
    anyhow::bail!("this whiskerd was built without plotting (cargo feature `plot`)")
}

/// `whiskerd export`: one CSV per message type.
fn export_cmd(input: &std::path::Path, dir: &std::path::Path) -> anyhow::Result<()> {
    let s = whiskerd::record::export::run(input, dir)
        .with_context(|| format!("exporting {}", input.display()))?;
    for (name, rows) in &s.rows {
        println!("{}/{name}.csv: {rows} rows", dir.display());
    }
    let r = &s.read_stats;
    println!(
        "{}: {} records; skipped: {} bad CRC, {} unknown id, {} undecodable, {} garbage bytes, {} truncated tail bytes; {} not exportable",
        input.display(), r.records, r.bad_crc, r.unknown_id, r.undecodable, r.garbage_bytes, r.truncated_tail_bytes, s.skipped
    );
    Ok(())
}

/// `whiskerd configure`: a starting vehicle configuration from the autopilot's parameters.
fn configure_cmd(a: ConfigureArgs) -> anyhow::Result<()> {
    let (base, base_name) = match &a.base {
        Some(p) => (whiskerd::config::Config::load(p)?, p.display().to_string()),
        None => (
            whiskerd::config::Config::from_toml_str(
                include_str!("../config/hexarotor.toml"),
                "config/hexarotor.toml",
            )?,
            "the shipped config/hexarotor.toml".to_string(),
        ),
    };
    let (url, out, mass, timeout) = (
        &a.from_autopilot,
        a.out.display().to_string(),
        a.mass,
        a.timeout,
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
    let measured = whiskerd::airframe::Measured {
        mass,
        arm_length: a.arm_length,
    };
    let text = whiskerd::airframe::starting_config(&af, &base, &base_name, url, measured)?;
    std::fs::write(&a.out, &text).with_context(|| format!("writing {out}"))?;
    println!(
        "{out}: {} ({} rotors, PWM {}, thrust_model_factor {}); {} parameters read, {} missing",
        af.frame,
        af.rotors.len(),
        af.rotors[0]
            .pwm_range
            .map_or("nominal".into(), |(lo, hi)| format!("{lo:.0}-{hi:.0} us")),
        af.thrust_model_factor
            .map_or("nominal".into(), |f| f.to_string()),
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
fn run_cmd(path: PathBuf) -> anyhow::Result<()> {
    use whiskerd::config::WhiskerSource;
    init_logging();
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

/// `whiskerd replay`: the estimates of recorded flights, or the Table I comparison.
fn replay_cmd(a: ReplayArgs) -> anyhow::Result<()> {
    init_logging();
    let config = a.config.config;
    let cfg = whiskerd::config::Config::load(&config)?;
    let offsets = whiskerd::sensor::cli::load_offsets(&cfg, &config)?;
    if let Some(model) = a.compare_lstm {
        // Table I: the model-based filter, the LSTM-fed filter and the network alone.
        let records = whiskerd::replay::read_files(&a.files)?;
        let t = whiskerd::replay::table1(&cfg, &offsets, &records, &model)?;
        let name: Vec<String> = a.files.iter().map(|f| f.display().to_string()).collect();
        print!("{}", whiskerd::replay::format_table1(&t, &name.join(" ")));
        return Ok(());
    }
    let opts = whiskerd::replay::ReplayOptions {
        out: a.out,
        csv: a.csv,
        window_s: a.window,
    };
    print!(
        "{}",
        whiskerd::replay::command(&cfg, &offsets, &a.files, &opts)?
    );
    Ok(())
}

/// `whiskerd train`: trains, saves the model, prints the summary.
fn train_cmd(a: TrainArgs) -> anyhow::Result<()> {
    init_logging();
    let mut c = whiskerd::train::TrainCommand::default();
    c.opts.epochs = a.epochs;
    c.opts.lr = a.lr;
    c.opts.seq_len = a.seq;
    c.opts.batch_size = a.batch;
    c.opts.seed = a.seed;
    c.files = a.files;
    c.val = a.val;
    c.out = a.out;
    c.progress_line = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let config = a.config.config;
    let cfg = whiskerd::config::Config::load(&config)?;
    let offsets = whiskerd::sensor::cli::load_offsets(&cfg, &config)?;
    let summary = whiskerd::train::command(&cfg, &offsets, &c, &mut std::io::stderr())?;
    print!("{summary}");
    Ok(())
}

/// `whiskerd ablate`: the ablation table of each recording (whisker offsets zeroed on the
/// ground before take-off by the pipeline unless `--no-ground-zero`: then only the
/// configuration's calibration file).
fn ablate_cmd(a: AblateArgs) -> anyhow::Result<()> {
    // The replays' contact and reset messages are per variant: warnings only by default.
    if std::env::var_os("RUST_LOG").is_none() {
        std::env::set_var("RUST_LOG", "warn");
    }
    init_logging();
    let config = a.config.config;
    let opts = whiskerd::replay::ablation::AblationOptions::default();
    let mut cfg = whiskerd::config::Config::load(&config)?;
    if a.no_ground_zero {
        cfg.daemon.ground_zero_s = 0.0;
    }
    let offsets = whiskerd::sensor::cli::load_offsets(&cfg, &config)?;
    print!(
        "{}",
        whiskerd::replay::ablation::command(&cfg, &offsets, &a.files, &opts)?
    );
    Ok(())
}

/// `whiskerd sysid`: identification on recordings, one flight per file.
fn sysid_cmd(a: SysidArgs) -> anyhow::Result<()> {
    init_logging();
    let opts = whiskerd::sysid::command::SysidOptions {
        write_config: a.write_config,
        thrust_scale: a.thrust_scale,
    };
    let config = a.config.config;
    let cfg = whiskerd::config::Config::load(&config)?;
    let offsets = whiskerd::sensor::cli::load_offsets(&cfg, &config)?;
    let (_, text) =
        whiskerd::sysid::command::run(a.kind, &cfg, &config, &offsets, &a.files, &opts)?;
    print!("{text}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    fn parse(args: &[&str]) -> Command {
        Cli::try_parse_from(std::iter::once("whiskerd").chain(args.iter().copied()))
            .unwrap_or_else(|e| panic!("{args:?}: {e}"))
            .command
    }

    fn paths(v: &[PathBuf]) -> Vec<&str> {
        v.iter().map(|p| p.to_str().unwrap()).collect()
    }

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    /// The invocations the README, the service file and the scripts use.
    #[test]
    fn documented_invocations_parse() {
        let Command::Run(a) = parse(&["run", "--config", "/etc/whiskerd/whiskerd.toml"]) else {
            panic!("run")
        };
        assert_eq!(a.config, PathBuf::from("/etc/whiskerd/whiskerd.toml"));

        let Command::Replay(a) = parse(&[
            "replay", "F.tlog", "G.tlog", "--config", "c.toml", "--out", "E.tlog", "--csv",
            "E.csv", "--window", "2.5",
        ]) else {
            panic!("replay")
        };
        assert_eq!(paths(&a.files), ["F.tlog", "G.tlog"]);
        assert_eq!(a.config.config, PathBuf::from("c.toml"));
        assert_eq!(a.out, Some("E.tlog".into()));
        assert_eq!(a.csv, Some("E.csv".into()));
        assert_eq!(a.window, Some(2.5));
        assert_eq!(a.compare_lstm, None);

        let Command::Replay(a) = parse(&["replay", "T.tlog", "--compare-lstm", "m.safetensors"])
        else {
            panic!("replay")
        };
        assert_eq!(a.config.config, PathBuf::from(DEFAULT_CONFIG));
        assert_eq!(a.compare_lstm, Some("m.safetensors".into()));

        let Command::Train(a) = parse(&[
            "train", "C.tlog", "J.tlog", "--val", "V1.tlog", "V2.tlog", "--out", "m.st",
            "--epochs", "3", "--lr", "1e-3", "--seq", "7", "--batch", "16", "--seed", "9",
        ]) else {
            panic!("train")
        };
        assert_eq!(paths(&a.files), ["C.tlog", "J.tlog"]);
        assert_eq!(paths(&a.val), ["V1.tlog", "V2.tlog"]);
        assert_eq!(a.out, PathBuf::from("m.st"));
        assert_eq!(
            (a.epochs, a.lr, a.seq, a.batch, a.seed),
            (3, 1e-3, 7, 16, 9)
        );

        let Command::Train(a) = parse(&["train", "C.tlog", "--out", "m.st"]) else {
            panic!("train")
        };
        let d = whiskerd::train::TrainOptions::default();
        assert!(a.val.is_empty());
        assert_eq!(
            (a.epochs, a.lr, a.seq, a.batch, a.seed),
            (d.epochs, d.lr, d.seq_len, d.batch_size, d.seed)
        );

        let Command::Sysid(a) = parse(&[
            "sysid",
            "whiskers",
            "F.tlog",
            "--config",
            "c.toml",
            "--write-config",
            "N.toml",
            "--thrust-scale",
            "0.9",
        ]) else {
            panic!("sysid")
        };
        assert_eq!(a.kind, whiskerd::sysid::command::SysidKind::Whiskers);
        assert_eq!(paths(&a.files), ["F.tlog"]);
        assert_eq!(a.write_config, Some("N.toml".into()));
        assert_eq!(a.thrust_scale, Some(0.9));

        let Command::Plot(a) = parse(&["plot", "F.tlog", "--out", "figs/"]) else {
            panic!("plot")
        };
        assert_eq!((a.input, a.out), ("F.tlog".into(), "figs/".into()));
        assert_eq!(a.config.config, PathBuf::from(DEFAULT_CONFIG));

        for args in [
            &["export", "F.tlog", "--csv", "out/"][..],
            &["export", "--csv", "out/", "F.tlog"],
        ] {
            let Command::Export(a) = parse(args) else {
                panic!("export")
            };
            assert_eq!((a.input, a.csv), ("F.tlog".into(), "out/".into()));
        }

        let Command::Ablate(a) = parse(&["ablate", "A.tlog", "B.tlog", "--no-ground-zero"]) else {
            panic!("ablate")
        };
        assert_eq!(paths(&a.files), ["A.tlog", "B.tlog"]);
        assert!(a.no_ground_zero);

        let Command::CheckConfig(a) = parse(&["check-config", "c.toml"]) else {
            panic!("check-config")
        };
        assert_eq!((a.file, a.config), (Some("c.toml".into()), None));

        let Command::Calibrate(a) = parse(&["calibrate", "--config", "c.toml", "--out", "o.toml"])
        else {
            panic!("calibrate")
        };
        assert_eq!(a.config.config, PathBuf::from("c.toml"));
        assert_eq!(a.out, Some("o.toml".into()));

        let Command::Configure(a) = parse(&[
            "configure",
            "--from-autopilot",
            "tcpout:127.0.0.1:5760",
            "--out",
            "v.toml",
            "--base",
            "b.toml",
            "--mass",
            "1.45",
        ]) else {
            panic!("configure")
        };
        assert_eq!(a.from_autopilot, "tcpout:127.0.0.1:5760");
        assert_eq!(a.out, PathBuf::from("v.toml"));
        assert_eq!(a.base, Some("b.toml".into()));
        assert_eq!((a.mass, a.timeout), (Some(1.45), 30.0));
    }

    #[test]
    fn bad_values_are_refused_by_the_parser() {
        for (args, msg) in [
            (&["run"][..], "--config <FILE>"),
            (&["replay"], "<FILE.tlog>"),
            (&["train", "a.tlog"], "--out <MODEL.safetensors>"),
            (
                &["train", "a.tlog", "--out", "m", "--batch", "0"],
                "`0` is not a whole number >= 1",
            ),
            (
                &["train", "a.tlog", "--out", "m", "--lr", "-0.001"],
                "`-0.001` is not a positive number",
            ),
            (&["sysid", "drag"], "<FILE.tlog>"),
            (
                &["sysid", "drag", "a.tlog", "--thrust-scale", "0"],
                "`0` is not a positive number",
            ),
            (&["plot", "F.tlog"], "--out <DIR>"),
            (&["check-config"], "Usage: whiskerd check-config <FILE>"),
            (
                &["check-config", "a.toml", "--config", "b.toml"],
                "cannot be used with",
            ),
            (&["configure", "--out", "x.toml"], "--from-autopilot <URL>"),
            (&["completions", "tcsh"], "invalid value 'tcsh'"),
        ] {
            let e = match Cli::try_parse_from(
                std::iter::once("whiskerd").chain(args.iter().copied()),
            ) {
                Ok(c) => panic!("{args:?} parsed: {:?}", c.command),
                Err(e) => e.to_string(),
            };
            assert!(e.contains(msg), "{args:?}: {e}");
        }
    }
}
