//! Thrust-curve identification (issue 7, item 1).
//!
//! In a segment without horizontal motion the vertical force balance (NED) gives the
//! thrust the rotors must have produced, `T = m (g − a_z) / (cos φ cos θ)` (the drag
//! identification's formula plus the vertical acceleration), while the config's rotor
//! model gives `T_model = Σ_i T_max,i ((1 − f) u_i + f u_i²)` from the throttles. The fit
//! `T = s · T_model` gives the thrust scale `s`; with the shape factor free,
//! `T = a Σ T_max u + b Σ T_max u²` gives `s = a + b`, `f = b / (a + b)`.
//!
//! # What is observable
//! In steady hover a constant vertical touch force (or a payload, or a mass error) and a
//! thrust-scale error look exactly alike: both shift the thrust needed for a given
//! throttle by a constant. Fly the identification without contact. The shape factor is
//! observable only when the throttle varies (vertical manoeuvres): in hover alone the
//! scale and shape are collinear and only the scale is reported.

use super::{is_hover, least_squares, segment_mask, Flight, LsFit, SysidError};
use crate::config::Config;
use crate::model::RotorModel;
use nalgebra::{DMatrix, DVector};
use std::fmt;

/// Result of `sysid thrust`.
#[derive(Debug, Clone)]
pub struct ThrustResult {
    /// Scale-only fit: β = [s].
    pub scale_fit: LsFit,
    /// Scale and shape: β = [a, b]; `None` if the data cannot separate them.
    pub shape_fit: Option<LsFit>,
    /// Shape factor f = b/(a+b) and its 95 % half-width, when observable.
    pub shape: Option<(f64, f64)>,
    /// Samples from hover segments.
    pub n_hover: usize,
    /// Samples from vertical manoeuvres.
    pub n_vertical: usize,
    /// Throttle range covered (mean over rotors).
    pub throttle_range: (f64, f64),
}

impl ThrustResult {
    /// The identified thrust scale.
    pub fn scale(&self) -> f64 {
        self.scale_fit.beta[0]
    }
}

impl fmt::Display for ThrustResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.scale_fit;
        writeln!(
            f,
            "thrust identification: {} hover + {} vertical-manoeuvre samples, mean throttle {:.3}–{:.3}",
            self.n_hover, self.n_vertical, self.throttle_range.0, self.throttle_range.1
        )?;
        writeln!(
            f,
            "  thrust scale s = {:.4} ± {:.4} (real thrust = s × config curve), R² = {:.4}",
            s.beta[0],
            s.ci95(0),
            s.r2
        )?;
        match self.shape {
            Some((fs, ci)) => writeln!(f, "  curve shape factor f = {fs:.3} ± {ci:.3}")?,
            None => writeln!(
                f,
                "  curve shape factor: not observable (throttle range too small; fly vertical manoeuvres)"
            )?,
        }
        writeln!(
            f,
            "  note: in steady hover a constant vertical touch force and a thrust-scale error look alike; identify without contact"
        )
    }
}

/// Fits the thrust scale (and the shape factor when observable).
pub fn identify(flights: &[Flight], cfg: &Config) -> Result<ThrustResult, SysidError> {
    let rotors = RotorModel::from_config(cfg).map_err(|e| SysidError::Config {
        file: "config".into(),
        message: e.to_string(),
    })?;
    let (m, g) = (cfg.vehicle.mass, cfg.vehicle.gravity);
    let mut rows: Vec<(f64, f64, f64, f64)> = Vec::new(); // (T_req, T_model, Σ T_max u, Σ T_max u²)
    let (mut n_hover, mut n_vertical) = (0, 0);
    let (mut umin, mut umax) = (f64::INFINITY, 0.0f64);
    for fl in flights {
        let hover = segment_mask(fl, 1.0, is_hover);
        let vertical = segment_mask(fl, 0.5, |s| {
            let airborne =
                s.throttle[..s.n_rotors].iter().sum::<f64>() / s.n_rotors.max(1) as f64 > 0.1;
            airborne
                && s.v_w.xy().norm() < 0.3
                && s.a_w.xy().norm() < 0.3
                && s.omega_b.norm() < 0.3
                && !is_hover(s)
        });
        let mut t_last = f64::NEG_INFINITY;
        for ((s, h), v) in fl.samples.iter().zip(hover).zip(vertical) {
            if !(h || v) || s.t - t_last < 0.05 || s.n_rotors != rotors.len() {
                continue;
            }
            t_last = s.t;
            let (roll, pitch) = super::roll_pitch(&s.q_wb);
            let t_req = m * (g - s.a_w.z) / (roll.cos() * pitch.cos());
            let (mut tm, mut lin, mut quad) = (0.0, 0.0, 0.0);
            for i in 0..rotors.len() {
                let u = s.throttle[i].clamp(0.0, 1.0);
                tm += rotors.thrust(i, u);
                let tmax = rotors.thrust(i, 1.0);
                lin += tmax * u;
                quad += tmax * u * u;
            }
            let um = s.throttle[..s.n_rotors].iter().sum::<f64>() / s.n_rotors as f64;
            umin = umin.min(um);
            umax = umax.max(um);
            rows.push((t_req, tm, lin, quad));
            if h {
                n_hover += 1;
            } else {
                n_vertical += 1;
            }
        }
    }
    let n = rows.len();
    if n < 10 {
        return Err(SysidError::TooFewSamples {
            what: "thrust",
            have: n,
            need: 10,
        });
    }
    let y = DVector::from_iterator(n, rows.iter().map(|r| r.0));
    let scale_fit = least_squares(
        "thrust scale",
        &DMatrix::from_fn(n, 1, |i, _| rows[i].1),
        &y,
    )?;
    let shape_fit = least_squares(
        "thrust shape",
        &DMatrix::from_fn(n, 2, |i, j| if j == 0 { rows[i].2 } else { rows[i].3 }),
        &y,
    )
    .ok();
    let shape = shape_fit.as_ref().and_then(|sf| {
        let (a, b) = (sf.beta[0], sf.beta[1]);
        let f = b / (a + b);
        // Crude propagation: the shape's uncertainty is dominated by b's.
        let ci = (1.96 * sf.std_err[1] / (a + b)).abs();
        (ci < 0.1 && (0.0..=1.0).contains(&f)).then_some((f, ci))
    });
    Ok(ThrustResult {
        scale_fit,
        shape_fit,
        shape,
        n_hover,
        n_vertical,
        throttle_range: (umin, umax),
    })
}
