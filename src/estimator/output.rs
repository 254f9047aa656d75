//! The filter output y of the paper: f_touch_w, v_wind_w, v_inf_b, f_drag_w with
//! covariances, plus the total external force. v_inf_b and the forces get their
//! covariances through the unscented transform of `eq:rel_airflow_in_body` and
//! `eq:drag_force` (plus the rotor drag of [`crate::model::rotor_drag_w`]) over the
//! relevant 9-dimensional part of the state.

use super::filter::WindForceFilter;
use super::state::idx;
use super::types::{Estimate, Estimated3, FilterStatus};
use super::ut::unscented_transform;
use crate::model::{relative_airflow_b, DragModel};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// The covariance of three 3-vector blocks of the state, then `N − 9` scalars.
fn sub_covariance<const N: usize>(
    p: &super::state::Covariance,
    blocks: [usize; 3],
    scalars: &[usize],
) -> SMatrix<f64, N, N> {
    let mut rows = [0usize; N];
    for (bi, &b) in blocks.iter().enumerate() {
        for k in 0..3 {
            rows[3 * bi + k] = b + k;
        }
    }
    rows[9..].copy_from_slice(scalars);
    SMatrix::<f64, N, N>::from_fn(|r, c| p[(rows[r], rows[c])])
}

fn v3<const N: usize>(x: &SVector<f64, N>, k: usize) -> Vector3<f64> {
    Vector3::new(x[3 * k], x[3 * k + 1], x[3 * k + 2])
}

/// (f_drag, f_drag + f_touch) as one 6-vector.
fn forces6(fd: Vector3<f64>, f_touch: Vector3<f64>) -> SVector<f64, 6> {
    let fe = fd + f_touch;
    SVector::<f64, 6>::new(fd.x, fd.y, fd.z, fe.x, fe.y, fe.z)
}

impl WindForceFilter {
    /// The current estimate. When the filter is not running (uninitialized or diverged),
    /// `status` says so and the covariances are NaN.
    pub fn estimate(&self) -> Estimate {
        let x = &self.x;
        let p = &self.p;
        let block = |i: usize| Estimated3 {
            mean: Vector3::new(0.0, 0.0, 0.0),
            cov: p.fixed_view::<3, 3>(i, i).into_owned(),
        };
        let mut f_touch = block(idx::F_TOUCH);
        f_touch.mean = x.f_touch_w;
        let mut v_wind = block(idx::V_WIND);
        v_wind.mean = x.v_wind_w;
        let nan = Estimated3 {
            mean: Vector3::repeat(f64::NAN),
            cov: Matrix3::repeat(f64::NAN),
        };
        let mut v_air = nan;
        let mut f_drag = nan;
        let mut f_ext = nan;
        let mut status = self.status;
        if status == FilterStatus::Running {
            // v_inf_b over (δp, v, v_wind).
            let q = x.q_wb;
            let p9 = sub_covariance::<9>(p, [idx::ATT, idx::V, idx::V_WIND], &[]);
            let mut m9 = SVector::<f64, 9>::zeros();
            m9.fixed_rows_mut::<3>(3).copy_from(&x.v_w);
            m9.fixed_rows_mut::<3>(6).copy_from(&x.v_wind_w);
            let air = unscented_transform(&m9, &p9, &self.weights9, |s| {
                let qs = q * super::attitude::grp_to_quat(&v3(s, 0));
                relative_airflow_b(&qs, &v3(s, 2), &v3(s, 1))
            });
            // f_drag and f_drag + f_touch over (v, f_touch, v_wind), and the wind's
            // fall-off when it is estimated. The rotor drag's thrust is the held f_cmd
            // times the mean thrust scale and its rotor axis the mean attitude's body z:
            // the attitude's σ (~mrad) moves the in-plane projection by a negligible
            // amount, the scale's σ (~1 %) the rotor drag by 1 %.
            let drag: DragModel = self.drag;
            let z_b_w = q * Vector3::z();
            let thrust = self.held_control().f_cmd * x.thrust_scale;
            let blocks = [idx::V, idx::F_TOUCH, idx::V_WIND];
            let mut m10 = SVector::<f64, 10>::zeros();
            m10.fixed_rows_mut::<3>(0).copy_from(&x.v_w);
            m10.fixed_rows_mut::<3>(3).copy_from(&x.f_touch_w);
            m10.fixed_rows_mut::<3>(6).copy_from(&x.v_wind_w);
            m10[9] = x.wind_falloff;
            let forces = match &self.process.spread {
                None => {
                    let p9f = sub_covariance::<9>(p, blocks, &[]);
                    let m9f = m10.fixed_rows::<9>(0).into_owned();
                    unscented_transform(&m9f, &p9f, &self.weights9, |s| {
                        let fd = drag.total_force_w(&v3(s, 2), &v3(s, 0), &q, &z_b_w, thrust);
                        forces6(fd, v3(s, 1))
                    })
                    .map(|r| (r.mean, r.cov))
                }
                Some(sp) => {
                    let p10 = sub_covariance::<10>(p, blocks, &[idx::WIND_FALLOFF]);
                    unscented_transform(&m10, &p10, &self.weights10, |s| {
                        let (wind, v) = (v3(s, 2), v3(s, 0));
                        let fd =
                            drag.total_force_in_falloff_w(&wind, &v, &q, &z_b_w, thrust, s[9], sp);
                        forces6(fd, v3(s, 1))
                    })
                    .map(|r| (r.mean, r.cov))
                }
            };
            match (air, forces) {
                (Ok(a), Ok((f_mean, f_cov))) => {
                    v_air = Estimated3 {
                        mean: a.mean,
                        cov: a.cov,
                    };
                    f_drag = Estimated3 {
                        mean: f_mean.fixed_rows::<3>(0).into_owned(),
                        cov: f_cov.fixed_view::<3, 3>(0, 0).into_owned(),
                    };
                    f_ext = Estimated3 {
                        mean: f_mean.fixed_rows::<3>(3).into_owned(),
                        cov: f_cov.fixed_view::<3, 3>(3, 3).into_owned(),
                    };
                }
                _ => status = FilterStatus::Diverged,
            }
        } else {
            f_touch.cov = Matrix3::repeat(f64::NAN);
            v_wind.cov = Matrix3::repeat(f64::NAN);
        }
        Estimate {
            t_us: self.t_us,
            status,
            f_touch_w: f_touch,
            v_wind_w: v_wind,
            v_air_b: v_air,
            f_drag_w: f_drag,
            f_ext_w: f_ext,
            wind_touch_separable: status == FilterStatus::Running && self.separable(),
            airborne: self.thrust_mode.airborne,
            p_w: x.p_w,
            q_wb: x.q_wb,
            v_w: x.v_w,
            omega_b: x.omega_b,
            thrust_scale: (
                x.thrust_scale,
                p[(idx::THRUST_SCALE, idx::THRUST_SCALE)].max(0.0).sqrt(),
            ),
            wind_falloff: (
                x.wind_falloff,
                p[(idx::WIND_FALLOFF, idx::WIND_FALLOFF)].max(0.0).sqrt(),
            ),
        }
    }
}
