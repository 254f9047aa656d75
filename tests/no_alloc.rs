//! Proof that the filter's hot path does not touch the heap: a counting global allocator
//! counts allocations made on this test's thread while a flag is up, and a 2 s run of
//! predictions, every update type (fused and gated), estimates and a reset + re-init
//! must make none.
//!
//! Its own test binary so that no other test's allocations interfere; the count is per
//! thread, so its two tests (the shipped configuration, and the paper's with every issue-7
//! option off) may run in parallel.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::{Vector2, Vector3};
use whiskerd::config::Config;
use whiskerd::estimator::synthetic::{Event, Scenario, SyntheticRun};
use whiskerd::estimator::{EstimatorError, UpdateOutcome, WhiskerAngles, WindForceFilter};

struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    if ARMED.with(Cell::get) {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn shipped() -> Config {
    Config::from_toml_str(include_str!("../config/hexarotor.toml"), "hexarotor.toml").unwrap()
}

#[test]
fn predict_update_and_estimate_do_not_allocate() {
    run_without_allocating(&shipped());
}

/// The other code paths: the paper's small-angle whisker model, uniform wind, no thrust
/// scale, no wash.
#[test]
fn the_papers_configuration_does_not_allocate() {
    let paper = whiskerd::replay::ablation::variant_config(&shipped(), "paper").unwrap();
    run_without_allocating(&paper);
}

/// A 2 s synthetic run through the filter built from `cfg`, counted.
fn run_without_allocating(cfg: &Config) {
    let sc = Scenario {
        wind_w: Vector3::new(3.0, 0.0, 0.0),
        touch_w: Vector3::new(0.0, 2.0, 0.0),
        airflow: true,
        ..Scenario::default()
    };
    // Generate the inputs before counting (the generator is not under test).
    let mut gen = SyntheticRun::new(cfg, sc, 3);
    let mut events: Vec<Event> = Vec::with_capacity(1000);
    while gen.time_us() < 2_000_000 {
        events.extend(gen.events().into_iter().flatten());
        gen.advance();
    }
    let mut glitch = WhiskerAngles::default();
    for i in 0..4 {
        glitch.theta[i] = Some(Vector2::new(0.0, 3.0));
    }
    let mut f = WindForceFilter::new(cfg).unwrap();

    // Check the counter works at all.
    ARMED.with(|a| a.set(true));
    let probe = std::hint::black_box(vec![1u8; 16]);
    ARMED.with(|a| a.set(false));
    drop(probe);
    assert_eq!(ALLOCATIONS.with(|n| n.replace(0)), 1);

    let mut fused = 0;
    let mut gated = 0;
    let mut reinit = false;
    ARMED.with(|a| a.set(true));
    for ev in &events {
        match ev.apply_to(&mut f) {
            Ok(Some(UpdateOutcome::Fused { .. })) => fused += 1,
            Ok(_) | Err(EstimatorError::NotInitialized) => {}
            Err(e) => panic!("{e}"),
        }
        if let Event::Whiskers(t, _) = ev {
            if let Ok(UpdateOutcome::Gated { .. }) = f.update_whiskers(*t, &glitch) {
                gated += 1;
            }
            let e = f.estimate();
            std::hint::black_box(&e);
            if *t > 1_000_000 && !reinit {
                f.reset();
                reinit = true;
            }
        }
        // Errors (formatted nowhere) do not allocate either.
        let _ =
            std::hint::black_box(f.predict_to(0, &whiskerd::estimator::ControlInput::default()));
    }
    ARMED.with(|a| a.set(false));
    let n = ALLOCATIONS.with(Cell::get);
    assert!(fused > 300 && gated > 50, "fused {fused} gated {gated}");
    assert!(reinit && f.counters().resets == 1);
    assert_eq!(n, 0, "{n} heap allocations in the filter's hot path");
}
