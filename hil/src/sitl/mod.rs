//! Real autopilots as the world around the daemon: software-in-the-loop builds started by
//! the tests, each in its own scratch directory, stopped by PID when the guard drops.
//!
//! - [`ArduPilotSitl`]: ArduCopter SITL (`arducopter`, its built-in multicopter physics),
//!   found at `WHISKERD_SITL`, `../shared/sitl/` next to the repository, or
//!   `/work/shared/sitl/`.
//! - [`gcs::Gcs`]: a minimal ground station over TCP that records every frame it hears
//!   with its arrival time, sets parameters and message intervals, and sends commands.
//! - [`ardupilot`]: the ArduCopter flight sequence (GUIDED, arm, take-off, position
//!   targets, land).
//! - [`trajectory`]: a square, and circles with heave, as moving position targets.
//! - [`whiskers`]: a router between the autopilot and the daemon that adds WHISKER_RAW
//!   from the `hil` whisker physics on the simulator's own truth.

pub mod ardupilot;
pub mod gcs;
pub mod trajectory;
pub mod whiskers;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Why a SITL could not be started or driven.
#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    /// Filesystem or process error.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// The process ended early.
    #[error("SITL exited early ({status}); its output:\n{log}")]
    Exited {
        /// Exit status.
        status: String,
        /// The tail of its output.
        log: String,
    },
    /// Something did not happen in time.
    #[error("timed out after {0:.1} s waiting for {1}")]
    Timeout(f64, String),
    /// The autopilot refused a command or parameter.
    #[error("{0}")]
    Refused(String),
}

fn io_err(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> SitlError {
    let what = what.into();
    move |source| SitlError::Io { what, source }
}

/// The first SITL directory holding `binary` among: the environment variable `env_var`,
/// `../shared/<dir_name>` next to the repository checkout, `/work/shared/<dir_name>`.
/// `None` (with the places looked at) when absent: the caller skips with a message.
pub fn locate(env_var: &str, dir_name: &str, binary: &str) -> Result<PathBuf, String> {
    let mut tried = Vec::new();
    if let Some(p) = std::env::var_os(env_var) {
        let p = PathBuf::from(p);
        if p.join(binary).is_file() {
            return Ok(p);
        }
        tried.push(format!("{env_var}={}", p.display()));
    }
    // hil's manifest is <repo>/hil; the shared directory sits next to <repo>.
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for p in [
        repo.join("..").join("shared").join(dir_name),
        PathBuf::from("/work/shared").join(dir_name),
    ] {
        if p.join(binary).is_file() {
            return Ok(p);
        }
        tried.push(p.display().to_string());
    }
    Err(format!(
        "no {binary} found (looked in {}; set {env_var} to its directory)",
        tried.join(", ")
    ))
}

/// `found`, or `None` after printing why the test is skipped; with
/// `WHISKERD_REQUIRE_SITL=1` (CI, where the builds are present) a missing build panics
/// instead.
pub fn or_skip(found: Result<PathBuf, String>, test: &str) -> Option<PathBuf> {
    match found {
        Ok(p) => Some(p),
        Err(why) if std::env::var("WHISKERD_REQUIRE_SITL").is_ok_and(|v| v == "1") => {
            panic!("{test}: {why} (WHISKERD_REQUIRE_SITL=1)")
        }
        Err(why) => {
            eprintln!("SKIPPED {test}: {why}");
            None
        }
    }
}

/// A scratch directory removed on drop.
#[derive(Debug)]
pub struct ScratchDir(PathBuf);

impl ScratchDir {
    /// A fresh, empty `<tmp>/<tag>-<pid>` directory.
    pub fn new(tag: &str) -> Result<Self, SitlError> {
        let p = std::env::temp_dir().join(format!("{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).map_err(io_err(format!("create {}", p.display())))?;
        Ok(ScratchDir(p))
    }
    /// Its path.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A child process killed (by its PID) and reaped on drop.
#[derive(Debug)]
pub struct ProcessGuard {
    child: Option<Child>,
    log: PathBuf,
}

impl ProcessGuard {
    /// Spawns `cmd` with stdout and stderr to `log`.
    pub fn spawn(mut cmd: Command, log: PathBuf) -> Result<Self, SitlError> {
        let out =
            std::fs::File::create(&log).map_err(io_err(format!("create {}", log.display())))?;
        let err = out.try_clone().map_err(io_err("dup log"))?;
        cmd.stdin(Stdio::null()).stdout(out).stderr(err);
        let child = cmd.spawn().map_err(io_err(format!("start {cmd:?}")))?;
        Ok(ProcessGuard {
            child: Some(child),
            log,
        })
    }
    /// The process id.
    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }
    /// The last `n` lines of its output.
    pub fn log_tail(&self, n: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }
    /// An error if the process has ended.
    pub fn check_alive(&mut self) -> Result<(), SitlError> {
        let Some(c) = self.child.as_mut() else {
            return Ok(());
        };
        match c.try_wait() {
            Ok(Some(status)) => Err(SitlError::Exited {
                status: status.to_string(),
                log: self.log_tail(30),
            }),
            _ => Ok(()),
        }
    }
    /// Kills (SIGKILL to its PID) and reaps the process.
    pub fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for ProcessGuard {
    fn drop(&mut self) {
        self.stop();
    }
}

/// How to start ArduCopter SITL.
#[derive(Debug, Clone)]
pub struct ArduPilotOptions {
    /// `--model` (`hexa`, `quad`, `octa`, `+`, `x`).
    pub model: String,
    /// `-I N`: every TCP port is 5760 + 10·N and up.
    pub instance: u8,
    /// `--speedup` at start (SIM_SPEEDUP can be changed at run time).
    pub speedup: f64,
    /// Default parameter files from the SITL directory, in order (e.g. `copter.parm`,
    /// `copter-hexa.parm`); the extra parameters come last.
    pub defaults: Vec<String>,
    /// Extra parameters (written to `EXTRA.parm` in the scratch directory).
    pub params: Vec<(String, f64)>,
    /// `--home LAT,LON,ALT,HDG`.
    pub home: String,
}

impl ArduPilotOptions {
    /// A hexa on instance `instance`, the README's home, starting at `speedup`.
    pub fn hexa(instance: u8, speedup: f64) -> Self {
        ArduPilotOptions {
            model: "hexa".into(),
            instance,
            speedup,
            defaults: vec!["copter.parm".into(), "copter-hexa.parm".into()],
            params: vec![("ARMING_CHECK".into(), 0.0)],
            home: "-35.363261,149.165230,584,353".into(),
        }
    }
    /// Adds (or replaces) an extra parameter.
    pub fn param(mut self, name: &str, value: f64) -> Self {
        self.params.retain(|(n, _)| n != name);
        self.params.push((name.to_string(), value));
        self
    }
}

/// A running ArduCopter SITL, killed on drop.
#[derive(Debug)]
pub struct ArduPilotSitl {
    // Declared first: dropped (killed) before the scratch directory is removed.
    process: ProcessGuard,
    dir: ScratchDir,
    opts: ArduPilotOptions,
    started: Instant,
}

impl ArduPilotSitl {
    /// The directory of `arducopter`, or why there is none.
    pub fn locate() -> Result<PathBuf, String> {
        locate("WHISKERD_SITL", "sitl", "arducopter")
    }

    /// Starts `arducopter` from `sitl_dir` in a scratch directory. It waits for a client
    /// on SERIAL0 ([`Self::serial_port`]`(0)`) before it runs.
    pub fn start(sitl_dir: &Path, opts: ArduPilotOptions) -> Result<Self, SitlError> {
        let dir = ScratchDir::new(&format!("whiskerd-sitl-I{}", opts.instance))?;
        let extra = dir.path().join("EXTRA.parm");
        let text: String = opts
            .params
            .iter()
            .map(|(n, v)| format!("{n} {v}\n"))
            .collect();
        std::fs::write(&extra, text).map_err(io_err("write EXTRA.parm"))?;
        let mut defaults: Vec<String> = opts
            .defaults
            .iter()
            .map(|f| sitl_dir.join(f).display().to_string())
            .collect();
        defaults.push(extra.display().to_string());
        let mut cmd = Command::new(sitl_dir.join("arducopter"));
        cmd.current_dir(dir.path())
            .arg("--model")
            .arg(&opts.model)
            .arg("--speedup")
            .arg(opts.speedup.to_string())
            .arg("-w")
            .arg("--defaults")
            .arg(defaults.join(","))
            .arg(format!("-I{}", opts.instance))
            .arg("--home")
            .arg(&opts.home);
        let process = ProcessGuard::spawn(cmd, dir.path().join("sitl.log"))?;
        let mut s = ArduPilotSitl {
            process,
            dir,
            opts,
            started: Instant::now(),
        };
        s.wait_listening(0, Duration::from_secs(20))?;
        Ok(s)
    }

    /// TCP port of SERIAL`n` (0: 5760, 1: 5762, 2: 5763, plus 10 per instance).
    pub fn serial_port(&self, n: u8) -> u16 {
        let base = match n {
            0 => 5760,
            1 => 5762,
            _ => 5763,
        };
        base + 10 * u16::from(self.opts.instance)
    }

    /// The options it was started with.
    pub fn options(&self) -> &ArduPilotOptions {
        &self.opts
    }

    /// The scratch directory (its `logs/` hold the dataflash log).
    pub fn dir(&self) -> &Path {
        self.dir.path()
    }

    /// The process id.
    pub fn pid(&self) -> Option<u32> {
        self.process.pid()
    }

    /// The last lines of its console output.
    pub fn log_tail(&self, n: usize) -> String {
        self.process.log_tail(n)
    }

    /// An error if SITL has exited.
    pub fn check_alive(&mut self) -> Result<(), SitlError> {
        self.process.check_alive()
    }

    fn wait_listening(&mut self, serial: u8, timeout: Duration) -> Result<(), SitlError> {
        let port = self.serial_port(serial);
        let end = Instant::now() + timeout;
        // SITL prints the port once it listens on it.
        let needle = format!("SERIAL{serial} on TCP port {port}");
        while Instant::now() < end {
            self.process.check_alive()?;
            if std::fs::read_to_string(self.dir.path().join("sitl.log"))
                .is_ok_and(|t| t.contains(&needle))
            {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Err(SitlError::Timeout(
            self.started.elapsed().as_secs_f64(),
            format!("`{needle}`; output:\n{}", self.log_tail(20)),
        ))
    }
}
