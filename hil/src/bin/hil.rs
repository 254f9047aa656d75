//! The `hil` command line: fly a scenario of the simulated world.
//!
//! `demo` runs the whole system with no hardware: the mock autopilot flying the scenario in
//! real time, the whiskers on the emulated I2C bus (or the bridge), and the daemon.
//!
//! Fast mode (`fly`): the world is stepped as fast as the CPU allows and a per-phase summary
//! of the truth is printed. `--record` writes the flight as the daemon would have recorded
//! it (`hil::recording`: the mock autopilot's streams, the daemon's stream requests, whisker
//! readings, truth) to a `.tlog`.

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use hil::autopilot::ProfileKind;
use hil::scenario::Scenario;
use hil::sim::{Sim, StepOutput};
use hil::trajectory::Phase;
use std::path::PathBuf;

/// The simulated world around whiskerd: a multirotor with whiskers in wind and touch, and a
/// mock autopilot (PX4 or ArduPilot) that streams it over MAVLink.
///
/// `hil demo` runs the whole system with no hardware. `hil fly` writes simulated flights
/// for `whiskerd replay`, `sysid` and `train`; `hil live` and `hil sitl-whiskers` feed a
/// daemon running in another process.
#[derive(Debug, Parser)]
#[command(name = "hil", version, propagate_version = true, max_term_width = 100)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Fly a scenario as fast as the CPU allows and print a summary of the truth per phase;
    /// optionally record the flight as the daemon would have.
    Fly(FlyArgs),
    /// Run the whole system without hardware: the mock autopilot flies the scenario in real
    /// time, the daemon estimates, and the estimates are printed beside the truth.
    Demo(DemoArgs),
    /// Fly a scenario in real time with the mock autopilot on a MAVLink socket, for a daemon
    /// (or a ground station) in another process.
    Live(hil::autopilot::live::LiveArgs),
    /// Simulate whisker readings on an autopilot SITL's truth and route them to the daemon
    /// with every autopilot frame (until interrupted).
    SitlWhiskers(hil::sitl::whiskers::RouterArgs),
    /// Fly the paper's experiments in the simulated world and write a report (Markdown page
    /// with PNG figures and CSV tables, each beside the paper's numbers).
    Report(ReportArgs),
    /// Print a shell completion script (e.g. `hil completions bash`).
    Completions(whiskerd::cli::CompletionsArgs),
}

/// Parsed command line of `hil fly`.
#[derive(Debug, PartialEq, Args)]
struct FlyArgs {
    /// Scenario file (TOML): vehicle, wind, touch, trajectory.
    scenario: String,
    /// Seed of the world's noise [default: the scenario's].
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Record the flight as the daemon would have (autopilot streams, whisker readings,
    /// truth) to this .tlog.
    #[arg(long, value_name = "FILE.tlog", visible_alias = "out")]
    record: Option<PathBuf>,
    /// Which autopilot's streams the recording holds.
    #[arg(long, value_enum, ignore_case = true, requires = "record", default_value_t = ProfileKind::Px4)]
    profile: ProfileKind,
}

/// Parsed command line of `hil demo`.
#[derive(Debug, Args)]
struct DemoArgs {
    /// Scenario file (TOML) [default: hil/scenarios/four_phase.toml].
    scenario: Option<PathBuf>,
    /// Which autopilot the mock imitates.
    #[arg(long, value_enum, ignore_case = true, default_value_t = ProfileKind::Px4)]
    profile: ProfileKind,
    /// The whiskers come as WHISKER_RAW from the mock's whisker bridge instead of the
    /// emulated I2C bus.
    #[arg(long)]
    bridge: bool,
    /// Stop after this long [s] [default: when the scenario ends].
    #[arg(
        long,
        value_name = "S",
        value_parser = whiskerd::cli::positive,
        allow_negative_numbers = true
    )]
    seconds: Option<f64>,
    /// The daemon records its flight into this directory [default: no recording].
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
    /// Also publish the estimates to this ground-station endpoint (e.g.
    /// `udpout:127.0.0.1:14550`); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    gcs: Vec<String>,
    /// Seed of the world's noise [default: the scenario's].
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
}

/// Parsed command line of `hil report`.
#[derive(Debug, PartialEq, Args)]
struct ReportArgs {
    /// Directory the report is written into (created; files in it are replaced).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Shorter flights and training: every figure and table in about two minutes.
    #[arg(long)]
    quick: bool,
}

#[derive(Default)]
struct PhaseStats {
    start: f64,
    end: f64,
    max_speed: f64,
    max_tilt_deg: f64,
    max_wind: f64,
    max_drag: f64,
    max_touch: f64,
    max_track_err: f64,
}

fn phase_name(p: Phase) -> String {
    match p {
        Phase::Idle => "idle".into(),
        Phase::Takeoff => "take-off".into(),
        Phase::Transit(i) => format!("transit to {i}"),
        Phase::Execute(i) => format!("execute {i}"),
        Phase::Return => "return".into(),
        Phase::Land => "land".into(),
        Phase::Landed => "landed".into(),
    }
}

fn fly(a: &FlyArgs) -> anyhow::Result<()> {
    let loaded = Scenario::load(&a.scenario)?;
    let mut sim = Sim::new(&loaded.scenario, &loaded.truth, a.seed)?;
    println!(
        "{}: {} (vehicle {}, seed {})",
        loaded.file.display(),
        loaded.scenario.name,
        loaded.config_file.display(),
        sim.seed()
    );
    let mut recorder = match &a.record {
        Some(path) => {
            let w = whiskerd::record::TlogWriter::create(path, Default::default())?;
            let mut opts = hil::recording::RecordingOptions::for_scenario(&loaded.scenario);
            opts.profile = a.profile;
            Some(hil::recording::FastRecorder::new(w, opts))
        }
        None => None,
    };
    let wall = std::time::Instant::now();
    let mut phases: Vec<(Phase, PhaseStats)> = Vec::new();
    let (mut n_imu, mut n_odo, mut n_whisker) = (0u64, 0u64, 0u64);
    while !sim.finished() {
        let o: StepOutput = sim.step();
        if let Some(r) = recorder.as_mut() {
            r.record_step(&sim, &o)?;
        }
        n_imu += o.imu.is_some() as u64;
        n_odo += o.odometry.is_some() as u64;
        n_whisker += o.whiskers_due as u64;
        let tr = &o.truth;
        if phases.last().map(|(p, _)| *p) != Some(tr.phase) {
            phases.push((
                tr.phase,
                PhaseStats {
                    start: tr.t,
                    ..PhaseStats::default()
                },
            ));
        }
        let s = &mut phases.last_mut().expect("pushed").1;
        s.end = tr.t;
        s.max_speed = s.max_speed.max(tr.v_w.norm());
        let z_b = tr.q_bw * nalgebra::Vector3::z();
        s.max_tilt_deg = s
            .max_tilt_deg
            .max(z_b.z.clamp(-1.0, 1.0).acos().to_degrees());
        s.max_wind = s.max_wind.max(tr.v_wind_w.norm());
        s.max_drag = s.max_drag.max(tr.f_drag_w.norm());
        s.max_touch = s.max_touch.max(tr.f_touch_w.norm());
        s.max_track_err = s.max_track_err.max((tr.p_w - tr.reference.p_w).norm());
    }
    let secs = wall.elapsed().as_secs_f64();
    println!(
        "{:<14} {:>8} {:>8} {:>9} {:>8} {:>8} {:>8} {:>8} {:>9}",
        "phase",
        "start s",
        "end s",
        "max v m/s",
        "tilt deg",
        "wind m/s",
        "drag N",
        "touch N",
        "track m"
    );
    for (p, s) in &phases {
        println!(
            "{:<14} {:>8.2} {:>8.2} {:>9.2} {:>8.1} {:>8.2} {:>8.2} {:>8.2} {:>9.3}",
            phase_name(*p),
            s.start,
            s.end,
            s.max_speed,
            s.max_tilt_deg,
            s.max_wind,
            s.max_drag,
            s.max_touch,
            s.max_track_err
        );
    }
    let t = sim.truth();
    println!(
        "simulated {:.1} s in {:.2} s ({:.0}x real time); {} IMU, {} odometry, {} whisker samples; ended {} at ({:.3}, {:.3}, {:.3}) m",
        sim.time(),
        secs,
        sim.time() / secs.max(1e-9),
        n_imu,
        n_odo,
        n_whisker,
        phase_name(t.phase),
        t.p_w.x,
        t.p_w.y,
        t.p_w.z
    );
    if let Some(r) = recorder {
        use mavlink::Message;
        let counts = r.counts().clone();
        let s = r.finish()?;
        println!(
            "recorded {} messages ({} bytes) to {}",
            s.records,
            s.bytes,
            s.segments
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        for (id, n) in counts {
            let name = whiskerd::dialect::MavMessage::default_message_from_id(id)
                .map(|m| m.message_name())
                .unwrap_or("?");
            println!(
                "  {name:<24} {n:>8}  ({:.1} Hz)",
                n as f64 / sim.time().max(1e-9)
            );
        }
    }
    Ok(())
}

/// `hil demo`: the mock autopilot flies the scenario in real time and the daemon estimates
/// against it; estimates are printed beside the truth once a second.
fn demo(a: DemoArgs) -> anyhow::Result<()> {
    use hil::demo::{prepare, workspace_path, DemoOptions};
    use whiskerd::config::WhiskerSource;
    let mut opts = DemoOptions::new(
        a.scenario
            .unwrap_or_else(|| workspace_path("hil/scenarios/four_phase.toml")),
    );
    opts.profile = a.profile;
    if a.bridge {
        opts.whiskers = WhiskerSource::Mavlink;
    }
    opts.record_dir = a.record;
    opts.outputs = a.gcs;
    opts.seed = a.seed;
    let seconds = a.seconds;
    let demo = prepare(&opts)?;
    let hil::demo::Demo {
        mock,
        config,
        mut context,
        ..
    } = demo;
    println!(
        "hil demo: {} as {:?}, whiskers {:?}; daemon on {}{}",
        opts.scenario.display(),
        opts.profile,
        opts.whiskers,
        config.daemon.autopilot,
        seconds.map(|s| format!(", {s} s")).unwrap_or_default()
    );
    context.status_period = None;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    context.estimates = Some(tx);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let mock = std::sync::Arc::new(mock);
    let m = mock.clone();
    let summary = rt.block_on(async move {
        let printer = async {
            let mut last_print = std::time::Instant::now();
            while let Some(r) = rx.recv().await {
                if last_print.elapsed() < std::time::Duration::from_secs(1) {
                    continue;
                }
                last_print = std::time::Instant::now();
                print_estimate(&r, m.truth_now().as_ref());
            }
        };
        let stop = async {
            let started = std::time::Instant::now();
            loop {
                tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                if m.finished() || seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s) {
                    break;
                }
            }
        };
        let shutdown = async {
            tokio::select! {
                _ = stop => {}
                _ = tokio::signal::ctrl_c() => {}
            }
        };
        let daemon = whiskerd::daemon::run(config, context, shutdown);
        tokio::select! {
            s = daemon => s,
            _ = printer => unreachable!("the estimate channel outlives the daemon"),
        }
    })?;
    println!(
        "daemon: {} estimates, {} messages published, {} inputs ({} late), recording {:?}",
        summary.pipeline.estimates,
        summary.published,
        summary.pipeline.processed,
        summary.pipeline.late,
        summary.recording
    );
    if let Ok(m) = std::sync::Arc::try_unwrap(mock) {
        m.stop();
    }
    Ok(())
}

fn print_estimate(r: &whiskerd::pipeline::Report, truth: Option<&hil::sim::Truth>) {
    let v = |x: &nalgebra::Vector3<f64>| format!("{:6.2} {:6.2} {:6.2}", x.x, x.y, x.z);
    let e = &r.estimate;
    println!(
        "t {:8.1}  wind NED {} (truth {})  touch NED {} N (truth {})  drag {} N  [{}]",
        truth.map_or(f64::NAN, |t| t.t),
        v(&e.v_wind_w.mean),
        truth.map_or("-".into(), |t| v(&t.v_wind_w)),
        v(&e.f_touch_w.mean),
        truth.map_or("-".into(), |t| v(&t.f_touch_w)),
        v(&e.f_drag_w.mean),
        whiskerd::pipeline::health::describe(r.health)
    );
}

/// `hil sitl-whiskers`: whisker readings from the simulated physics on an autopilot SITL's
/// truth, routed to the daemon with every autopilot frame (runs until interrupted).
fn sitl_whiskers(args: &hil::sitl::whiskers::RouterArgs) -> anyhow::Result<()> {
    use hil::sitl::whiskers::run;
    let (opts, file) = args.options();
    let vehicle = hil::truth::TruthVehicle::load(&file)
        .with_context(|| format!("truth vehicle {}", file.display()))?;
    println!(
        "hil sitl-whiskers: {} <-> {}, whiskers of {} at {} Hz",
        opts.autopilot,
        opts.daemon,
        file.display(),
        opts.rate_hz
    );
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stats = run(&opts, &vehicle, stop)?;
    println!("{stats:?}");
    Ok(())
}

/// `hil report`: the paper's experiments, figures and tables.
fn report(a: &ReportArgs) -> anyhow::Result<()> {
    let s = hil::report::run(&hil::report::ReportOptions {
        out: a.out.clone(),
        quick: a.quick,
    })?;
    println!(
        "{} ({} figures, {} tables) in {:.1} s; checked: {} figures, {} tables, {} numbers",
        s.report.display(),
        s.figures.len(),
        s.tables.len(),
        s.wall_s,
        s.checked.figures,
        s.checked.tables,
        s.checked.numbers
    );
    Ok(())
}

/// Errors print their cause chain, usage errors exit with 2 ([`whiskerd::cli`]).
fn main() -> std::process::ExitCode {
    whiskerd::cli::main("hil", |cli: Cli| run(cli.command))
}

/// Runs one command.
fn run(command: Command) -> anyhow::Result<()> {
    whiskerd::cli::default_sigpipe();
    match command {
        Command::Fly(a) => fly(&a),
        Command::Demo(a) => demo(a),
        Command::Live(a) => Ok(hil::autopilot::live::run_live(&a)?),
        Command::SitlWhiskers(a) => sitl_whiskers(&a),
        Command::Report(a) => report(&a),
        Command::Completions(a) => a
            .write::<Cli>("hil", &mut std::io::stdout())
            .context("writing the completion script"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hil::autopilot::ProfileKind::{ArduPilot, Px4};

    fn parse_fly(args: &[&str]) -> Result<FlyArgs, String> {
        let argv = ["hil", "fly"].into_iter().chain(args.iter().copied());
        match Cli::try_parse_from(argv)
            .map_err(|e| e.to_string())?
            .command
        {
            Command::Fly(a) => Ok(a),
            c => panic!("not fly: {c:?}"),
        }
    }

    #[test]
    fn the_command_line_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }

    #[test]
    fn report_takes_an_output_directory() {
        let parse = |args: &[&str]| {
            let argv = ["hil", "report"].into_iter().chain(args.iter().copied());
            Cli::try_parse_from(argv).map(|c| c.command)
        };
        let Ok(Command::Report(a)) = parse(&["--out", "r/", "--quick"]) else {
            panic!("report")
        };
        assert_eq!(
            a,
            ReportArgs {
                out: "r/".into(),
                quick: true
            }
        );
        let e = parse(&["--quick"]).unwrap_err().to_string();
        assert!(e.contains("--out <DIR>"), "{e}");
    }

    #[test]
    fn cli_parsing_table() {
        let ok = [
            (vec!["a.toml"], ("a.toml", None, None, Px4)),
            (
                vec!["a.toml", "--seed", "7"],
                ("a.toml", Some(7), None, Px4),
            ),
            (
                vec!["--seed", "0", "b.toml"],
                ("b.toml", Some(0), None, Px4),
            ),
            (
                vec!["a.toml", "--record", "f.tlog"],
                ("a.toml", None, Some("f.tlog"), Px4),
            ),
            (
                vec!["--record", "f.tlog", "--profile", "ardupilot", "a.toml"],
                ("a.toml", None, Some("f.tlog"), ArduPilot),
            ),
            (
                vec!["--record", "f.tlog", "--profile", "ArduCopter", "a.toml"],
                ("a.toml", None, Some("f.tlog"), ArduPilot),
            ),
            (
                vec!["a.toml", "--out", "g.tlog"],
                ("a.toml", None, Some("g.tlog"), Px4),
            ),
        ];
        for (args, (sc, seed, record, profile)) in ok {
            let p = parse_fly(&args).unwrap();
            assert_eq!(
                p,
                FlyArgs {
                    scenario: sc.into(),
                    seed,
                    record: record.map(Into::into),
                    profile,
                }
            );
        }
        let bad = [
            (vec![], "required arguments were not provided"),
            (
                vec!["a.toml", "--seed"],
                "a value is required for '--seed <N>'",
            ),
            (
                vec!["a.toml", "--seed", "x"],
                "invalid value 'x' for '--seed <N>'",
            ),
            (vec!["a.toml", "--sed", "3"], "unexpected argument '--sed'"),
            (vec!["a.toml", "b.toml"], "unexpected argument 'b.toml'"),
            (
                vec!["a.toml", "--record"],
                "a value is required for '--record <FILE.tlog>'",
            ),
            (
                vec!["a.toml", "--record", "f.tlog", "--profile", "inav"],
                "invalid value 'inav' for '--profile <PROFILE>'",
            ),
            (vec!["a.toml", "--profile", "px4"], "--record <FILE.tlog>"),
        ];
        for (args, msg) in bad {
            let e = parse_fly(&args).unwrap_err();
            assert!(e.contains(msg), "{args:?}: {e}");
        }
    }
}
