//! [`World`]: the simulated world with its whisker sensors wired to emulated MLX90393
//! chips. Each [`World::step`] steps the [`Sim`] (vehicle, wind, whisker rods) and
//! writes each sensor's field at the chip into its emulated MLX90393; the chips' clock
//! follows simulation time.
//!
//! The emulated I2C bus ([`World::take_bus`]) is what an in-process daemon (or the
//! whisker bridge) reads the whiskers from, exactly as from `/dev/i2c-N`: chips at the
//! config's addresses, behind a TCA9548A at [`MUX_ADDRESS`] if any sensor names a mux
//! channel. Take it once; later calls return `None`.

use std::sync::Arc;

use crate::truth::TruthVehicle;

use crate::i2c::{ChipHandle, EmulatedBus, SetupError, SimClock};
use crate::scenario::Scenario;
use crate::sim::{Sim, SimError, StepOutput};
use crate::whisker::WhiskerTruth;

/// Address of the TCA9548A of the emulated bus.
pub const MUX_ADDRESS: u8 = 0x70;

/// Chip temperature written into the emulated chips [°C].
pub const CHIP_TEMPERATURE_C: f64 = 30.0;

/// Why a world could not be built.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The simulation (vehicle, scenario, whisker truth).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The emulated bus.
    #[error("emulated I2C bus")]
    Bus(#[from] SetupError),
}

/// The world: a [`Sim`] (which integrates the whisker rods every step) and the
/// emulated chips its whisker fields are written into.
pub struct World {
    sim: Sim,
    chips: Vec<ChipHandle>,
    clock: SimClock,
    bus: Option<EmulatedBus>,
    last: StepOutput,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("t", &self.sim.time())
            .field("chips", &self.chips.len())
            .finish()
    }
}

impl World {
    /// A world for `scenario` flying `vehicle` (whisker truth from the scenario's
    /// `[whiskers]` table); `seed` overrides the scenario's seed.
    pub fn new(
        scenario: &Scenario,
        vehicle: &TruthVehicle,
        seed: Option<u64>,
    ) -> Result<Self, WorldError> {
        let sim = Sim::new(scenario, vehicle, seed)?;
        let clock = SimClock::new();
        let mut bus = EmulatedBus::new(Arc::new(clock.clone()));
        if vehicle.whiskers.iter().any(|w| w.i2c.mux_channel.is_some()) {
            bus = bus.with_mux(MUX_ADDRESS);
        }
        let mut chips = Vec::with_capacity(vehicle.whiskers.len());
        for w in &vehicle.whiskers {
            let c = bus.add_chip(w.i2c.mux_channel, w.i2c.address)?;
            c.set_temperature_c(CHIP_TEMPERATURE_C);
            chips.push(c);
        }
        let last = StepOutput {
            truth: *sim.truth(),
            imu: None,
            odometry: None,
            motors: sim.motors(),
            whiskers_due: false,
        };
        let world = World {
            sim,
            chips,
            clock,
            bus: Some(bus),
            last,
        };
        world.write_chips();
        Ok(world)
    }

    fn write_chips(&self) {
        for (c, r) in self.chips.iter().zip(self.sim.whisker_readings()) {
            c.set_field_ut([r.b_chip_ut.x, r.b_chip_ut.y, r.b_chip_ut.z]);
        }
    }

    /// Advances the world by one physics step: the sim, then the chips' fields and
    /// clock.
    pub fn step(&mut self) -> &StepOutput {
        self.last = self.sim.step();
        self.write_chips();
        self.clock
            .advance_to_us((self.sim.time() * 1e6).round() as u64);
        &self.last
    }

    /// The last step's output.
    pub fn last(&self) -> &StepOutput {
        &self.last
    }

    /// The simulation.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The simulation, mutable (to add wind or touch on command).
    pub fn sim_mut(&mut self) -> &mut Sim {
        &mut self.sim
    }

    /// The latest whisker truth per sensor (config order).
    pub fn whisker_readings(&self) -> &[WhiskerTruth] {
        self.sim.whisker_readings()
    }

    /// The emulated chips (config order), e.g. to inject faults.
    pub fn chips(&self) -> &[ChipHandle] {
        &self.chips
    }

    /// The chips' clock (simulation time in µs).
    pub fn clock(&self) -> SimClock {
        self.clock.clone()
    }

    /// Takes the emulated I2C bus (once).
    pub fn take_bus(&mut self) -> Option<EmulatedBus> {
        self.bus.take()
    }
}
