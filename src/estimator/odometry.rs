//! Odometry aiding source: position, attitude, velocity and angular rate from the
//! autopilot's estimator (the paper's `z_odometry`), fused with the linear Kalman update
//! the paper prescribes. The attitude enters in error-state form: its innovation is the
//! GRP of `q̂⁻¹ ⊗ q_meas`, which the error state observes directly, so H is a selection
//! of the p, δp, v, ω blocks: `P Hᵀ` and `H P Hᵀ` are block selections, and the gain
//! update is the shared square-root-gain form ([`WindForceFilter::gain_update`]).

use super::attitude::attitude_difference;
use super::filter::{validate_odometry, Source, WindForceFilter, ODOMETRY_REJECTIONS_BEFORE_RESET};
use super::state::{idx, N_ERR};
use super::types::{EstimatorError, Odometry, UpdateOutcome};
use nalgebra::{SMatrix, SVector};

/// Error-state blocks the odometry observes, in measurement order.
const OBSERVED: [usize; 4] = [idx::P, idx::ATT, idx::V, idx::OMEGA];

impl WindForceFilter {
    /// Fuses an odometry sample at `t_us` (predicting there first with the held input).
    /// If the filter is uninitialized this sample initializes it.
    pub fn update_odometry(
        &mut self,
        t_us: u64,
        odom: &Odometry,
    ) -> Result<UpdateOutcome, EstimatorError> {
        if self.status == super::types::FilterStatus::Uninitialized {
            return match self.initialize(t_us, odom) {
                Ok(()) => Ok(UpdateOutcome::Initialized),
                Err(e) => {
                    self.counters.odometry.rejected_invalid += 1;
                    Err(e)
                }
            };
        }
        let q_meas = match validate_odometry(odom) {
            Ok(q) => q,
            Err(e) => {
                self.counters.odometry.rejected_invalid += 1;
                return Err(e);
            }
        };
        self.advance_for_update(t_us, Source::Odometry)?;

        // Innovation in measurement order (p, δp, v, ω).
        let mut nu = SVector::<f64, 12>::zeros();
        nu.fixed_rows_mut::<3>(0)
            .copy_from(&(odom.p_w - self.x.p_w));
        nu.fixed_rows_mut::<3>(3)
            .copy_from(&attitude_difference(&q_meas, &self.x.q_wb));
        nu.fixed_rows_mut::<3>(6)
            .copy_from(&(odom.v_w - self.x.v_w));
        nu.fixed_rows_mut::<3>(9)
            .copy_from(&(odom.omega_b - self.x.omega_b));

        // P Hᵀ (18×12) and S = H P Hᵀ + R (12×12) by selecting blocks.
        let mut pht = SMatrix::<f64, N_ERR, 12>::zeros();
        for (j, &b) in OBSERVED.iter().enumerate() {
            pht.fixed_columns_mut::<3>(3 * j)
                .copy_from(&self.p.fixed_columns::<3>(b));
        }
        let mut s = SMatrix::<f64, 12, 12>::from_diagonal(&self.r_odometry);
        for (j, &b) in OBSERVED.iter().enumerate() {
            // H P Hᵀ: the observed rows of P Hᵀ.
            let rows = pht.fixed_rows::<3>(b);
            let mut blk = s.fixed_rows_mut::<3>(3 * j);
            blk += rows;
        }
        let out = self.gain_update(Source::Odometry, &pht, &s, &nu, 12)?;
        match out {
            UpdateOutcome::Gated { nis, .. } => {
                self.odometry_gated_in_a_row += 1;
                if self.odometry_gated_in_a_row >= ODOMETRY_REJECTIONS_BEFORE_RESET {
                    self.reset_kinematics(odom, &q_meas);
                    return Ok(UpdateOutcome::KinematicsReset { nis });
                }
            }
            _ => {
                self.odometry_gated_in_a_row = 0;
                // The flight phase and the no-vertical-touch prior follow fused odometry
                // only (a gated sample leaves the state alone).
                self.update_thrust_scale_mode();
                self.no_touch_update()?;
            }
        }
        Ok(out)
    }

    /// Re-initializes p, q, v, ω (mean and covariance, cross-covariances cleared) from an
    /// odometry sample, keeping f_touch, v_wind and their covariance.
    fn reset_kinematics(&mut self, odom: &Odometry, q: &nalgebra::UnitQuaternion<f64>) {
        self.x.p_w = odom.p_w;
        self.x.q_wb = *q;
        self.x.v_w = odom.v_w;
        self.x.omega_b = odom.omega_b;
        for (j, &b) in OBSERVED.iter().enumerate() {
            for k in 0..3 {
                self.p.row_mut(b + k).fill(0.0);
                self.p.column_mut(b + k).fill(0.0);
                self.p[(b + k, b + k)] = self.r_odometry[3 * j + k];
            }
        }
        self.odometry_gated_in_a_row = 0;
        self.counters.kinematic_resets += 1;
        tracing::warn!("odometry rejected persistently: kinematic states re-initialized");
    }
}
