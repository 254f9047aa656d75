//! Pure physics of the paper's model-based approach, in the project's frames.
//!
//! Every function cites the label of the paper's equation it implements (*Touch the Wind*,
//! arXiv:2003.02305; `docs/design.md` §4 lists the labels).
//!
//! # Frames
//! The paper writes its equations with z up (gravity `−e3 g`, thrust `+e3_B f`). This
//! project uses world NED and body FRD. Both paper frames map to ours by the same
//! 180° rotation about x, `T = diag(1, −1, −1)`, so the paper's equations hold with
//! gravity `+e3 g` and thrust along `−z_B`. That conversion happens here, once
//! (see [`dynamics`], and the test `paper_z_up_equals_ned`); everything downstream works in
//! NED/FRD. Quaternions are Hamilton, body → world (`R_W^B` in the paper).

pub mod aero;
pub mod dynamics;
pub mod mass_loading;
pub mod rotor;
pub mod wash;
pub mod whisker;

pub use aero::{
    airflow_at_whisker_s, airflow_in_falloff_b, drag_force_w, relative_airflow_b,
    relative_airflow_w, rotor_drag_w, wind_falloff_factor, AirframeSpread, DragModel,
};
pub use dynamics::{quaternion_derivative, RigidBody};
pub use mass_loading::{mass_loading_deflection, specific_force_at_b};
pub use rotor::{ControlInput, RotorError, RotorModel, MAX_ROTORS};
pub use wash::prop_wash_b;
pub use whisker::{
    earth_field_chip_ut, field_to_angles, lumped_coefficient, whisker_deflection,
    whisker_deflection_tilted, FieldError, WhiskerGeometry, MAX_AXIAL_GAIN,
};
