//! Pure truth-physics functions of one whisker: rod geometry, fin drag, rod dynamics,
//! magnet dipole field and propeller wash. No state, no randomness.
//!
//! Everything here is in the sensor frame S (z along the rod at rest, base to tip; x, y
//! the deflection axes of `eq:from_b_to_theta`), SI units, unless a name says otherwise.
//! The estimator's model (`eq:whisker_measurement`: massless rod, small angles, isotropic
//! drag, θ read directly) is deliberately *not* used: this is the richer truth it has to
//! cope with.

use nalgebra::{Rotation3, Vector2, Vector3};

/// μ0 / 4π [T m / A].
pub const MU0_OVER_4PI: f64 = 1e-7;

/// The rotation of the rod relative to S for the deflection θ = (θx, θy).
///
/// The planar spring has no preferred axis, so the rod's attitude is the exponential map
/// of the rotation vector (θx, θy, 0): a tilt by |θ| about the in-plane axis θ/|θ|. To
/// first order this is a rotation by θx about x_S and θy about y_S, the paper's definition
/// (`eq:model:drag_and_spring`); at finite angles it is exact and symmetric in x and y.
pub fn rod_rotation(theta: &Vector2<f64>) -> Rotation3<f64> {
    Rotation3::new(Vector3::new(theta.x, theta.y, 0.0))
}

/// Unit vector along the rod (pivot → fins) in S for the deflection θ.
///
/// θy > 0 tilts the tip toward +x_S, θx > 0 tilts it toward −y_S (`eq:from_b_to_theta`).
pub fn rod_direction(theta: &Vector2<f64>) -> Vector3<f64> {
    let t = theta.norm();
    // sin(t)/t, with its series near 0 (relative error < 1e-16 for t < 1e-4).
    let sinc = if t < 1e-4 {
        1.0 - t * t / 6.0
    } else {
        t.sin() / t
    };
    Vector3::new(theta.y * sinc, -theta.x * sinc, t.cos())
}

/// Aerodynamic coefficients of the fin cluster.
#[derive(Debug, Clone, Copy)]
pub struct FinAero {
    /// Mean transverse drag coefficient K0 = ρ/2 c_D a_xy [N/(m/s)²]
    /// (`eq:model:whisker_drag`); the sensor's lumped c_i = K0 l / k for a torsional
    /// spring k [N m/rad] and lever arm l (the static small-angle balance k θ = l K0 v²).
    pub k_transverse: f64,
    /// Relative amplitude a of the eight-fin anisotropy: K(ψ) = K0 (1 + a cos 8(ψ − ψ0)).
    /// Airflow aligned with a fin (ψ = ψ0 + n·45°) sees K0 (1 + a), the most misaligned
    /// direction (ψ0 + 22.5° + n·45°) sees K0 (1 − a) (`fig:octaflower_comparison`).
    pub anisotropy: f64,
    /// Azimuth ψ0 of one fin in the rod frame, measured from x toward y \[rad\].
    pub fin_azimuth: f64,
    /// Axial drag coefficient along the rod [N/(m/s)²]; small (the paper's a_z ≈ 0).
    pub k_axial: f64,
}

impl FinAero {
    /// The azimuth-dependent transverse drag coefficient K(ψ) for airflow (ux, uy)
    /// across the rod, expressed in the rod frame. cos 8ψ is computed from
    /// Re((ux + i uy)⁸)/|u|⁸ (no trigonometry); for |u⊥| = 0 it returns K0.
    pub fn k_of_direction(&self, ux: f64, uy: f64) -> f64 {
        let r2 = ux * ux + uy * uy;
        if r2 <= 0.0 || self.anisotropy == 0.0 {
            return self.k_transverse;
        }
        // Rotate (ux, uy) by −ψ0 so that ψ is measured from the fin.
        let (s, c) = self.fin_azimuth.sin_cos();
        let x = c * ux + s * uy;
        let y = -s * ux + c * uy;
        // z⁸ with z = x + iy: square three times.
        let (mut a, mut b) = (x, y);
        for _ in 0..3 {
            let (a2, b2) = (a * a - b * b, 2.0 * a * b);
            a = a2;
            b = b2;
        }
        let cos8 = a / (r2 * r2 * r2 * r2);
        self.k_transverse * (1.0 + self.anisotropy * cos8)
    }

    /// Drag force on the fins \[N\] in the rod frame for the relative airflow `u_rod`
    /// (air velocity minus fin velocity) in the rod frame.
    ///
    /// Quadratic in the airflow as `eq:model:whisker_drag`, f = K |u| u per axis, with
    /// the transverse coefficient from [`FinAero::k_of_direction`] and the small axial
    /// coefficient along the rod.
    pub fn force_rod(&self, u_rod: &Vector3<f64>) -> Vector3<f64> {
        let speed = u_rod.norm();
        let k = self.k_of_direction(u_rod.x, u_rod.y);
        Vector3::new(
            k * speed * u_rod.x,
            k * speed * u_rod.y,
            self.k_axial * speed * u_rod.z,
        )
    }
}

/// Mechanical parameters of one rod (spring, fins, magnet) as the dynamics need them.
#[derive(Debug, Clone, Copy)]
pub struct RodMechanics {
    /// Pivot to the fins' centre of pressure l \[m\].
    pub length: f64,
    /// Transverse moment of inertia about the pivot I [kg m²].
    pub inertia: f64,
    /// First mass moment about the pivot along the rod, Σ m_i s_i [kg m] (fins and rod
    /// positive, the magnet below the pivot negative).
    pub mass_moment: f64,
    /// Torsional spring stiffness k [N m/rad].
    pub stiffness: f64,
    /// Viscous damping c [N m s/rad].
    pub damping: f64,
    /// Spring rest deflection θ0 (mounting offset of the rod) \[rad\].
    pub rest: Vector2<f64>,
    /// Tilt |θ| at which the rod touches the enclosure \[rad\].
    pub max_tilt: f64,
    /// Stiffness of the enclosure stop beyond `max_tilt` [N m/rad].
    pub stop_stiffness: f64,
    /// Damping of the stop while in contact [N m s/rad].
    pub stop_damping: f64,
}

impl RodMechanics {
    /// Elastic torque (x, y) in S [N m]: the spring toward θ0 and, beyond `max_tilt`,
    /// the enclosure stop pushing the rod back (no damping).
    pub fn elastic_torque(&self, theta: &Vector2<f64>) -> Vector2<f64> {
        let mut tau = -(theta - self.rest) * self.stiffness;
        let t = theta.norm();
        if t > self.max_tilt {
            tau -= theta * (self.stop_stiffness * (t - self.max_tilt) / t);
        }
        tau
    }

    /// Damping torque (x, y) in S [N m]: structural, plus the stop's while in contact
    /// (acting on the radial rate only).
    pub fn damping_torque(&self, theta: &Vector2<f64>, theta_dot: &Vector2<f64>) -> Vector2<f64> {
        let mut tau = -theta_dot * self.damping;
        let t = theta.norm();
        if t > self.max_tilt {
            let n = theta / t;
            tau -= n * (self.stop_damping * n.dot(theta_dot));
        }
        tau
    }
}

/// Per-step environment of one rod in S, held constant over a step (zero-order hold).
#[derive(Debug, Clone, Copy)]
pub struct RodForcing {
    /// Relative airflow at the fins' rest position [m/s]: air velocity (wind, prop wash)
    /// minus the velocity of that point of the vehicle.
    pub u_rest_s: Vector3<f64>,
    /// Angular velocity of the vehicle (so of the base) in S [rad/s].
    pub omega_s: Vector3<f64>,
    /// Angular acceleration of the vehicle in S [rad/s²].
    pub alpha_s: Vector3<f64>,
    /// Effective gravity at the pivot in S: g − a_pivot [m/s²] (gravity plus the
    /// pseudo-acceleration of the accelerating base).
    pub g_eff_s: Vector3<f64>,
}

/// The rod's state: deflection θ = (θx, θy) \[rad\] and its rate [rad/s].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RodState {
    /// Deflection (θx, θy) \[rad\].
    pub theta: Vector2<f64>,
    /// Deflection rate [rad/s].
    pub theta_dot: Vector2<f64>,
}

/// Torque about the pivot [N m] in S from everything except spring and structural
/// damping: fin drag at the tilted tip, gravity and base acceleration on the rod's mass,
/// the base's angular acceleration and the gyroscopic term.
///
/// This is the physics the paper's massless model (`eq:model:drag_and_spring`) drops:
/// the tip moves on a circle, the airflow is projected onto the tilted rod, the fins'
/// mass is loaded by g − a, and the rod rotates with the vehicle.
pub fn external_torque_s(
    state: &RodState,
    mech: &RodMechanics,
    aero: &FinAero,
    forcing: &RodForcing,
) -> Vector3<f64> {
    let rot = rod_rotation(&state.theta);
    let d = rot * Vector3::z();
    let l = mech.length;
    // Relative angular velocity of the rod w.r.t. the base (first order in θ).
    let w_rel = Vector3::new(state.theta_dot.x, state.theta_dot.y, 0.0);
    // Airflow relative to the moving fins: the fins sit at l d instead of l z (base
    // rotation) and swing with the rod.
    let tip = d * l;
    let u = forcing.u_rest_s - forcing.omega_s.cross(&(tip - Vector3::z() * l)) - w_rel.cross(&tip);
    let f_s = rot * aero.force_rod(&(rot.inverse() * u));
    let tau_drag = tip.cross(&f_s);
    // Gravity and pseudo-force of the accelerating pivot on the distributed mass.
    let tau_mass = (d * mech.mass_moment).cross(&forcing.g_eff_s);
    // Rigid slender rod about the pivot: inertia I (1 − d dᵀ). Euler's equation moves
    // −I α_base and −Ω × I Ω to the right-hand side, Ω = ω + ω_rel.
    let big_omega = forcing.omega_s + w_rel;
    let i_alpha = (forcing.alpha_s - d * d.dot(&forcing.alpha_s)) * mech.inertia;
    let gyro = big_omega.cross(&d) * (mech.inertia * d.dot(&big_omega));
    tau_drag + tau_mass - i_alpha + gyro
}

/// Time derivative of the rod state: I θ̈ = τ_xy − k (θ − θ0) − c θ̇ (+ the enclosure
/// stop beyond `max_tilt`).
///
/// The rod is a damped second-order system in each deflection axis; the coupling between
/// the axes and the non-linearity come from [`external_torque_s`].
pub fn rod_derivative(
    state: &RodState,
    mech: &RodMechanics,
    aero: &FinAero,
    forcing: &RodForcing,
) -> RodState {
    let tau = external_torque_s(state, mech, aero, forcing);
    let tau_xy = Vector2::new(tau.x, tau.y);
    let acc = (tau_xy
        + mech.elastic_torque(&state.theta)
        + mech.damping_torque(&state.theta, &state.theta_dot))
        / mech.inertia;
    RodState {
        theta: state.theta_dot,
        theta_dot: acc,
    }
}

/// Advances the rod by `h` seconds with one classical Runge–Kutta step (forcing held).
pub fn rk4_step(
    state: &RodState,
    mech: &RodMechanics,
    aero: &FinAero,
    forcing: &RodForcing,
    h: f64,
) -> RodState {
    let add = |s: &RodState, k: &RodState, f: f64| RodState {
        theta: s.theta + k.theta * f,
        theta_dot: s.theta_dot + k.theta_dot * f,
    };
    let k1 = rod_derivative(state, mech, aero, forcing);
    let k2 = rod_derivative(&add(state, &k1, h / 2.0), mech, aero, forcing);
    let k3 = rod_derivative(&add(state, &k2, h / 2.0), mech, aero, forcing);
    let k4 = rod_derivative(&add(state, &k3, h), mech, aero, forcing);
    RodState {
        theta: state.theta + (k1.theta + (k2.theta + k3.theta) * 2.0 + k4.theta) * (h / 6.0),
        theta_dot: state.theta_dot
            + (k1.theta_dot + (k2.theta_dot + k3.theta_dot) * 2.0 + k4.theta_dot) * (h / 6.0),
    }
}

/// Field of a point dipole \[T\]: B = μ0/(4π) (3 (m·r̂) r̂ − m) / |r|³.
///
/// `m` is the dipole moment [A m²], `r` the vector from the dipole to the field point \[m\].
pub fn dipole_field(m: &Vector3<f64>, r: &Vector3<f64>) -> Vector3<f64> {
    let rn = r.norm();
    let rh = r / rn;
    (rh * (3.0 * m.dot(&rh)) - m) * (MU0_OVER_4PI / (rn * rn * rn))
}

/// Geometry of the magnet and the chip below the pivot.
#[derive(Debug, Clone, Copy)]
pub struct MagnetGeometry {
    /// Dipole moment magnitude [A m²].
    pub moment: f64,
    /// +1 if the north pole faces the rod (moment along the rod), −1 if the south pole
    /// does (`eq:from_b_to_theta`: then −b is used).
    pub polarity: f64,
    /// Distance from the pivot down to the magnet's centre e \[m\]; the magnet hangs on the
    /// rod's axis below the pivot, so it swings on a circle of radius e.
    pub pivot_offset: f64,
    /// Distance from the magnet's rest position down to the chip's sensing point D \[m\].
    pub chip_distance: f64,
}

impl MagnetGeometry {
    /// The magnet's field at the chip \[T\] in S for the rod deflection θ.
    ///
    /// The magnet sits at −e d (d: rod direction) with moment ±m d, the chip at
    /// −(e + D) z. To first order in θ, b_x/b_z = −G θy and b_y/b_z = G θx with the
    /// geometric gain G = (1 + 3e/D)/2 (the x, y signs are flipped by the chip's
    /// mounting, see [`MagnetGeometry::first_order_gain`] and the array's chip frame).
    pub fn field_s(&self, theta: &Vector2<f64>) -> Vector3<f64> {
        let d = rod_direction(theta);
        let p_magnet = -d * self.pivot_offset;
        let p_chip = -Vector3::z() * (self.pivot_offset + self.chip_distance);
        dipole_field(&(d * (self.moment * self.polarity)), &(p_chip - p_magnet))
    }

    /// The first-order gain G = (1 + 3e/D)/2 between the rod angle and the angle of the
    /// field at the chip; G = 1 (e = D/3) makes `eq:from_b_to_theta` unbiased.
    pub fn first_order_gain(&self) -> f64 {
        0.5 * (1.0 + 3.0 * self.pivot_offset / self.chip_distance)
    }
}

/// `eq:from_b_to_theta` as the daemon's sensor driver applies it to a chip reading:
/// θx = −atan(b_y/b_z), θy = atan(b_x/b_z), with −b for a south-up magnet
/// (`polarity` = −1). Here only to check the truth against the paper's read-out.
pub fn theta_from_field(b: &Vector3<f64>, polarity: f64) -> Vector2<f64> {
    let b = b * polarity;
    Vector2::new(-(b.y / b.z).atan(), (b.x / b.z).atan())
}

/// The propeller-wash weight of one rotor at a point: how much of that rotor's hover
/// induced velocity v_h = √(T / (2 ρ A)) reaches the point (issue 7).
///
/// `rel_b` is the point minus the hub in body FRD; the rotor axis is z_B, its wake goes
/// toward +z_B (down). With ρ⊥ the distance from the rotor axis and h the distance
/// downstream of the disc (negative above it):
///   w = exp(−(max(ρ⊥ − R, 0)/L)²) · g(h),
///   g(h) = 1 + h/√(h² + R²) downstream (the on-axis induced velocity of an actuator
///   disc, 1 in the disc plane, → 2 far downstream), and its square upstream (inflow
///   above the disc is weaker and spread out).
///
/// This is a heuristic fit to the paper's observation (strings on top of the vehicle and
/// on the guards "mostly unaffected") and issue 7 (the guard sensors see a few tenths
/// of a m/s of vertical wash at hover): no claim beyond that.
pub fn wash_weight(rel_b: &Vector3<f64>, rotor_radius: f64, decay_length: f64) -> f64 {
    let radial = (rel_b.x * rel_b.x + rel_b.y * rel_b.y).sqrt();
    let outside = (radial - rotor_radius).max(0.0) / decay_length;
    let h = rel_b.z;
    let g = 1.0 + h / (h * h + rotor_radius * rotor_radius).sqrt();
    let axial = if h >= 0.0 { g } else { g * g };
    (-outside * outside).exp() * axial
}

/// Momentum-theory induced velocity at the disc for thrust `thrust` \[N\]:
/// v_h = √(T / (2 ρ A)) [m/s], zero for T ≤ 0.
pub fn induced_velocity(thrust: f64, air_density: f64, rotor_radius: f64) -> f64 {
    let area = std::f64::consts::PI * rotor_radius * rotor_radius;
    (thrust.max(0.0) / (2.0 * air_density * area)).sqrt()
}
