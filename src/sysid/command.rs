//! `whiskerd sysid drag|whiskers|thrust FILES… [--config FILE] [--write-config OUT]`: the
//! identifications on recordings, as a researcher runs them after a flight.
//!
//! Every file is one flight ([`super::recording`]); the report says how each was loaded,
//! prints the fit with its statistics and warnings, and (with `write_config`) writes the
//! identified values into a copy of the vehicle config, keeping its comments.

use super::recording::{load_flights, LoadOptions};
use super::{drag, thrust, whiskers, write_config, ConfigUpdate, Flight, SysidError};
use crate::config::Config;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Which identification.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SysidKind {
    /// μ1, μ2 and the rotor-drag coefficient from constant-altitude circle flights.
    Drag,
    /// The whisker coefficients c_i (and the wash κ_i) from flights without wind.
    Whiskers,
    /// The thrust-curve scale (and shape) from hover and vertical manoeuvres.
    Thrust,
}

impl std::str::FromStr for SysidKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "drag" => Ok(Self::Drag),
            "whiskers" => Ok(Self::Whiskers),
            "thrust" => Ok(Self::Thrust),
            o => Err(format!(
                "unknown identification `{o}` (drag, whiskers or thrust)"
            )),
        }
    }
}

/// Options of the command.
#[derive(Debug, Clone, Default)]
pub struct SysidOptions {
    /// Write the identified values into a copy of the config here.
    pub write_config: Option<PathBuf>,
    /// Thrust scale for the whisker fit's wash term (default: identified from the same
    /// flights' hover segments).
    pub thrust_scale: Option<f64>,
}

/// Everything one run identified (for tests and callers that want numbers, not text).
// One value per command run, returned once: its size does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum SysidOutcome {
    /// Drag result.
    Drag(drag::DragResult),
    /// Whisker result and the thrust scale used.
    Whiskers(whiskers::WhiskerResult, f64),
    /// Thrust result.
    Thrust(thrust::ThrustResult),
}

/// Runs identification `kind` on `files`; returns the outcome and the printed report.
pub fn run(
    kind: SysidKind,
    cfg: &Config,
    config_path: &Path,
    offsets: &[[f64; 2]],
    files: &[PathBuf],
    opt: &SysidOptions,
) -> Result<(SysidOutcome, String), SysidError> {
    let loaded = load_flights(files, cfg, offsets, &LoadOptions::default())?;
    let mut text = String::new();
    for (f, rep) in &loaded {
        let _ = writeln!(text, "{rep} ({:.1} s)", f.duration());
    }
    let flights: Vec<Flight> = loaded.into_iter().map(|(f, _)| f).collect();
    let mut update = ConfigUpdate::default();
    let outcome = match kind {
        SysidKind::Drag => {
            let d = drag::identify(&flights, cfg, &drag::DragOptions::default())?;
            let _ = write!(text, "{d}");
            update.drag = Some(d.mu());
            update.rotor_drag = Some(d.rotor_drag());
            update.quadratic_drag = Some(d.quadratic);
            SysidOutcome::Drag(d)
        }
        SysidKind::Thrust => {
            let t = thrust::identify(&flights, cfg)?;
            let _ = write!(text, "{t}");
            update.thrust_scale = Some(t.scale());
            SysidOutcome::Thrust(t)
        }
        SysidKind::Whiskers => {
            let scale = match opt.thrust_scale {
                Some(s) => {
                    let _ = writeln!(text, "thrust scale {s:.4} (given)");
                    s
                }
                None => {
                    let t = thrust::identify(&flights, cfg)?;
                    let _ = writeln!(
                        text,
                        "thrust scale {:.4} ± {:.4} (identified from the same flights' hover segments)",
                        t.scale(),
                        t.scale_fit.ci95(0)
                    );
                    t.scale()
                }
            };
            let w = whiskers::identify(
                &flights,
                cfg,
                &whiskers::WhiskerOptions {
                    thrust_scale: scale,
                    ..Default::default()
                },
            )?;
            let _ = write!(text, "{w}");
            // Only physical values the data support; what is kept or held to physics is
            // said (`WhiskerResult::config_values`).
            for (i, s) in w.sensors.iter().enumerate() {
                let Some(v) = w.config_values(i) else {
                    continue;
                };
                if let Some(c) = v.coeff {
                    update.whisker_coeffs.push((s.id, c));
                }
                if let Some(k) = v.wash {
                    update.whisker_wash.push((s.id, k));
                }
                if let Some(l) = v.mass {
                    update.whisker_mass.push((s.id, l));
                }
                for n in &v.notes {
                    let _ = writeln!(text, "  whisker {}: {n}", s.id);
                }
            }
            SysidOutcome::Whiskers(w, scale)
        }
    };
    if let Some(out) = &opt.write_config {
        write_config(config_path, out, &update)?;
        let _ = writeln!(
            text,
            "wrote {} (from {})",
            out.display(),
            config_path.display()
        );
    }
    Ok((outcome, text))
}
