//! Bring-up commands: `whiskerd sensors --config FILE` (live readout per sensor) and
//! `whiskerd calibrate --config FILE [--out FILE]` (offset calibration at rest).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use embedded_hal::i2c::I2c;

use crate::config::{Config, ConfigError};
use crate::sensor::bus::SharedBus;
use crate::sensor::linux;
use crate::sensor::sampler::{Sampler, SamplerError, SystemTimebase, Timebase, WhiskerEvent};
use crate::sensor::whisker::{
    Calibration, CalibrationAccumulator, CalibrationError, SampleStatus, SensorState,
};

/// Errors of the bring-up commands.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Building the sampler (bus open errors name the device and the fix).
    #[error(transparent)]
    Sampler(#[from] SamplerError),
    /// Calibration file.
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    /// Calibration rejected for one or more sensors.
    #[error("calibration rejected:\n  {}", .0.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("\n  "))]
    Rejected(Vec<CalibrationError>),
    /// No whiskers configured, or no calibration path.
    #[error("{0}")]
    Usage(String),
    /// The sampler thread could not be started or stopped.
    #[error("sampler thread: {0}")]
    Thread(String),
}

/// Offsets from the configured calibration file, or zeros (with a warning) if none is
/// configured or the file does not exist yet.
pub fn load_offsets(cfg: &Config, config_path: &Path) -> Result<Vec<[f64; 2]>, CliError> {
    match cfg.sensors.calibration_path(config_path) {
        Some(p) if p.exists() => Ok(Calibration::load(&p)?.offsets_for(&cfg.whiskers, &p)?),
        Some(p) => {
            tracing::warn!(file = %p.display(), "no calibration yet: zero offsets (run `whiskerd calibrate`)");
            Ok(vec![[0.0; 2]; cfg.whiskers.len()])
        }
        None => {
            tracing::warn!("sensors.calibration_file not set: zero offsets");
            Ok(vec![[0.0; 2]; cfg.whiskers.len()])
        }
    }
}

/// The sampler over the Linux I2C buses of `cfg` (opened here), timed by `timebase`.
pub fn linux_sampler(
    cfg: &Config,
    offsets: &[[f64; 2]],
    timebase: SystemTimebase,
) -> Result<Sampler<crate::sensor::bus::BusDevice<linux::I2cdev>, SystemTimebase>, CliError> {
    if cfg.whiskers.is_empty() {
        return Err(CliError::Usage("no [[whiskers]] configured".into()));
    }
    Ok(Sampler::from_config(
        cfg,
        offsets,
        |path| linux::open(path).map(SharedBus::new),
        timebase,
    )?)
}

/// Runs `cfg.sensors.calibration_samples` cycles and computes the offsets of every
/// sensor; any sensor whose readings show motion or a dead sensor rejects the whole
/// calibration (all reasons are reported). The sampler must use zero offsets.
pub fn calibrate_with<I2C: I2c, T: Timebase>(
    sampler: &mut Sampler<I2C, T>,
    cfg: &Config,
) -> Result<Calibration, CliError> {
    sampler.init_all();
    let mut acc: Vec<_> = cfg
        .whiskers
        .iter()
        .map(|w| CalibrationAccumulator::new(w.id))
        .collect();
    for _ in 0..cfg.sensors.calibration_samples {
        let ev = sampler.cycle();
        for (a, s) in acc.iter_mut().zip(&ev.sensors) {
            a.add(s);
        }
    }
    let mut sensors = Vec::new();
    let mut errors = Vec::new();
    for a in &acc {
        match a.finish(cfg.sensors.calibration_max_spread_rad) {
            Ok(o) => sensors.push(o),
            Err(e) => errors.push(e),
        }
    }
    if !errors.is_empty() {
        return Err(CliError::Rejected(errors));
    }
    Ok(Calibration {
        created_unix_s: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        samples: cfg.sensors.calibration_samples,
        sensors,
    })
}

/// `whiskerd calibrate`: calibrates on the real buses and writes the file (the
/// configured `sensors.calibration_file`, or `out`).
pub fn calibrate(config_path: &Path, out: Option<PathBuf>) -> Result<PathBuf, CliError> {
    let cfg = Config::load(config_path)?;
    let path = out
        .or_else(|| cfg.sensors.calibration_path(config_path))
        .ok_or_else(|| {
            CliError::Usage(
                "no output file: set sensors.calibration_file in the configuration or pass --out FILE"
                    .into(),
            )
        })?;
    let zeros = vec![[0.0; 2]; cfg.whiskers.len()];
    let mut sampler = linux_sampler(&cfg, &zeros, SystemTimebase::new())?;
    println!(
        "calibrating {} whiskers: {} readings at {} Hz — keep the vehicle still, motors off",
        cfg.whiskers.len(),
        cfg.sensors.calibration_samples,
        cfg.sensors.rate_hz
    );
    let cal = calibrate_with(&mut sampler, &cfg)?;
    cal.save(&path)?;
    for s in &cal.sensors {
        println!(
            "sensor {}: θ offset ({:+.3}°, {:+.3}°), spread ({:.3}°, {:.3}°), |b| {:.0} µT",
            s.id,
            s.theta_offset_rad[0].to_degrees(),
            s.theta_offset_rad[1].to_degrees(),
            s.theta_spread_rad[0].to_degrees(),
            s.theta_spread_rad[1].to_degrees(),
            s.b_mean_ut.iter().map(|x| x * x).sum::<f64>().sqrt()
        );
    }
    println!("wrote {}", path.display());
    Ok(path)
}

/// One screen of the live readout: per sensor b, |b|, θ, status, error counters and the
/// good-reading rate over the last window.
pub fn format_readout(cfg: &Config, ev: &WhiskerEvent, rates_hz: &[f64]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "whiskerd sensors — cycle {}  t {:.3} s  jitter max {} µs  overruns {}  dropped {}",
        ev.cycle,
        ev.t_mid.as_secs_f64(),
        ev.stats.max_jitter_us,
        ev.stats.overruns,
        ev.stats.dropped_events
    );
    let _ = writeln!(
        s,
        "{:>3} {:<14} {:>27} {:>8} {:>17} {:<10} {:<7} {:>6} {:>6} {:>6} {:>7}",
        "id",
        "name",
        "b [µT] (x, y, z)",
        "|b|",
        "θ [°] (x, y)",
        "status",
        "state",
        "errors",
        "outl",
        "resets",
        "rate"
    );
    for (i, smp) in ev.sensors.iter().enumerate() {
        let name = cfg
            .whiskers
            .iter()
            .find(|w| w.id == smp.id)
            .map(|w| w.name.as_str())
            .unwrap_or("");
        let (b, norm) = match smp.b_ut {
            Some(b) => (
                format!("{:+8.1} {:+8.1} {:+8.1}", b[0], b[1], b[2]),
                format!("{:8.1}", b.iter().map(|x| x * x).sum::<f64>().sqrt()),
            ),
            None => ("—".into(), "—".into()),
        };
        let th = smp
            .theta
            .map(|t| format!("{:+7.2} {:+7.2}", t[0].to_degrees(), t[1].to_degrees()))
            .unwrap_or_else(|| "—".into());
        let status = match smp.status {
            SampleStatus::Ok => "ok".to_string(),
            SampleStatus::Outlier => "outlier".to_string(),
            SampleStatus::Fault(f) => format!("{f:?}"),
            SampleStatus::Skipped => "skipped".to_string(),
        };
        let state = match smp.state {
            SensorState::Healthy => "healthy",
            SensorState::Failed => "FAILED",
        };
        let _ = writeln!(
            s,
            "{:>3} {:<14} {:>27} {:>8} {:>17} {:<10} {:<7} {:>6} {:>6} {:>6} {:>5.1}Hz",
            smp.id,
            name,
            b,
            norm,
            th,
            status,
            state,
            smp.counters.errors(),
            smp.counters.outliers,
            smp.counters.resets,
            rates_hz.get(i).copied().unwrap_or(0.0)
        );
    }
    s
}

/// `whiskerd sensors`: live terminal readout until interrupted.
pub fn sensors(config_path: &Path) -> Result<(), CliError> {
    let cfg = Config::load(config_path)?;
    let offsets = load_offsets(&cfg, config_path)?;
    let sampler = linux_sampler(&cfg, &offsets, SystemTimebase::new())?;
    let handle = sampler
        .spawn(64)
        .map_err(|e| CliError::Thread(e.to_string()))?;
    let mut window_start = Instant::now();
    let mut ok_at_start: Vec<u64> = vec![0; cfg.whiskers.len()];
    let mut rates = vec![0.0; cfg.whiskers.len()];
    let mut last_print = Instant::now() - Duration::from_secs(1);
    loop {
        let ev = match handle.events.recv_timeout(Duration::from_secs(2)) {
            Ok(ev) => ev,
            Err(e) => return Err(CliError::Thread(format!("no whisker events: {e}"))),
        };
        let dt = window_start.elapsed().as_secs_f64();
        if dt >= 1.0 {
            for (i, s) in ev.sensors.iter().enumerate() {
                rates[i] = (s.counters.ok - ok_at_start[i]) as f64 / dt;
                ok_at_start[i] = s.counters.ok;
            }
            window_start = Instant::now();
        }
        if last_print.elapsed() >= Duration::from_millis(250) {
            print!("\x1b[2J\x1b[H{}", format_readout(&cfg, &ev, &rates));
            println!("(Ctrl-C to quit)");
            last_print = Instant::now();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::sampler::SamplerStats;
    use crate::sensor::whisker::{Fault, HealthCounters, SensorSample};

    #[test]
    fn readout_shows_every_sensor_with_units_and_status() {
        let cfg =
            Config::from_toml_str(include_str!("../../config/hexarotor.toml"), "t.toml").unwrap();
        let ok = SensorSample {
            id: 0,
            status: SampleStatus::Ok,
            state: SensorState::Healthy,
            chip_status: Some(0x03),
            raw: Some([0x8000, 0x8000, 0x9000]),
            raw_t: Some(46244),
            b_ut: Some([30.0, -40.0, 9000.0]),
            temperature_c: Some(25.0),
            theta: Some([0.01, -0.02]),
            counters: HealthCounters {
                ok: 50,
                outliers: 2,
                ..Default::default()
            },
        };
        let bad = SensorSample {
            id: 1,
            status: SampleStatus::Fault(Fault::Bus),
            state: SensorState::Failed,
            chip_status: None,
            raw: None,
            raw_t: None,
            b_ut: None,
            temperature_c: None,
            theta: None,
            counters: HealthCounters {
                bus_errors: 7,
                ..Default::default()
            },
        };
        let ev = WhiskerEvent {
            cycle: 12,
            t_mid: Duration::from_millis(250),
            jitter_us: 3,
            sensors: vec![ok, bad],
            stats: SamplerStats::default(),
        };
        let text = format_readout(&cfg, &ev, &[49.5, 0.0]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4, "{text}");
        assert!(
            lines[2].contains("top") && lines[2].contains("+9000.0"),
            "{text}"
        );
        assert!(lines[2].contains("9000.1"), "|b| {text}");
        assert!(
            lines[2].contains("+0.57") && lines[2].contains("-1.15"),
            "θ in degrees: {text}"
        );
        assert!(lines[2].contains("49.5Hz"), "{text}");
        assert!(
            lines[3].contains("Bus") && lines[3].contains("FAILED") && lines[3].contains(" 7 "),
            "{text}"
        );
    }
}
