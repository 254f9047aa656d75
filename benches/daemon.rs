//! Criterion benchmarks of the live daemon's CPU cost, on a fast-mode recording of the
//! simulated world (`hil/scenarios/daemon_check.toml`, PX4 profile, the daemon's default
//! requests): per second of flight 200 HIGHRES_IMU, 50 each of ODOMETRY,
//! ATTITUDE_QUATERNION and LOCAL_POSITION_NED, 50 each of SERVO_OUTPUT_RAW and
//! ACTUATOR_OUTPUT_STATUS, 4 × 50 WHISKER_RAW, 10 TIMESYNC, 1 HEARTBEAT (the simulator's
//! truth messages are left out: no real vehicle sends them).
//!
//! - `daemon/one_second_of_flight`: what `daemon::run` does with one second of frames,
//!   t = 10-11 s with the blowers on, on a pipeline warmed up on the first 10 s: MAVLink
//!   framing and CRC check of each frame ([`FrameDecoder`]), the link task's own input
//!   decoding ([`Decoder`], as the link does for its counters and stream watchdog), the
//!   recording of each frame ([`TlogWriter::write_raw`] to a file in the temporary
//!   directory, one flush per second as the daemon's flush policy does), the frontend and
//!   pipeline ([`FramePipeline`]: reorder window, clock alignment, PWM → wrench,
//!   whiskers, filter) and the publishing of its 10 Hz outputs ([`Publisher`]: WIND_COV,
//!   WIND, 3 DEBUG_VECT, AIRFLOW_ESTIMATE, each encoded and recorded). The median is the
//!   daemon's CPU time per second of flight at nominal rates (socket I/O and the tokio
//!   scheduling excluded).
//! - `daemon/replay_20s`: `whiskerd replay`'s core ([`replay::run_records`]) over the whole
//!   20 s recording from a fresh pipeline (× real time = 20 s / median; reading the file is
//!   `record/read_1s` in `benches/record.rs`).
//!
//! `cargo bench --bench daemon`

use criterion::{criterion_group, criterion_main, Criterion};
use hil::recording::{record_flight, RecordingOptions};
use hil::scenario::Scenario;
use hil::sim::Sim;
use mavlink_core::{MavHeader, Message};
use std::collections::BTreeMap;
use std::hint::black_box;
use std::path::PathBuf;
use whiskerd::dialect::MavMessage;
use whiskerd::link::framing::{encode_v2, Decoded, FrameDecoder};
use whiskerd::link::inputs::Decoder;
use whiskerd::pipeline::frontend::{decoder_config, FramePipeline};
use whiskerd::pipeline::pipeline_for;
use whiskerd::pipeline::publish::Publisher;
use whiskerd::record::{Record, TlogWriter, WriterOptions};
use whiskerd::replay;

const FLIGHT_S: f64 = 20.0;

fn bench(c: &mut Criterion) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let loaded = Scenario::load(root.join("hil/scenarios/daemon_check.toml")).unwrap();
    let cfg = loaded.config.clone();
    let mut sim = Sim::new(&loaded.scenario, &loaded.truth, None).unwrap();
    let dir = std::env::temp_dir().join(format!("whiskerd-bench-daemon-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("flight.tlog");
    let opts = WriterOptions {
        overwrite: true,
        ..WriterOptions::default()
    };
    let w = TlogWriter::create(&path, opts.clone()).unwrap();
    record_flight(
        &mut sim,
        w,
        RecordingOptions::for_scenario(&loaded.scenario),
        Some(FLIGHT_S),
    )
    .unwrap();
    let records = replay::read_files(std::slice::from_ref(&path)).unwrap();
    let _ = std::fs::remove_file(&path);
    let t0 = records[0].timestamp_us;
    let is_truth = |r: &Record| matches!(r.message, MavMessage::WHISKER_SIM_TRUTH(_));
    let (warm, second): (Vec<&Record>, Vec<&Record>) = records
        .iter()
        .filter(|r| r.timestamp_us < t0 + 11_000_000 && !is_truth(r))
        .partition(|r| r.timestamp_us < t0 + 10_000_000);
    let mut by_name: BTreeMap<&str, usize> = BTreeMap::new();
    for r in &second {
        *by_name.entry(r.message.message_name()).or_default() += 1;
    }
    println!("frames in the second fed: {} {by_name:?}", second.len());

    // The daemon's state after 10 s of flight.
    let mut feed = FramePipeline::new(&cfg, pipeline_for(&cfg, &[]).unwrap());
    let mut publisher = Publisher::new();
    let mut link_decoder = Decoder::new(decoder_config(&cfg));
    for r in &warm {
        let sys = r.header.system_id as u8;
        link_decoder.decode(r.header.component_id, &r.message, r.timestamp_us as i64);
        feed.recorded(r.timestamp_us, sys, r.header.component_id, &r.message);
        for o in feed.drain_outputs().collect::<Vec<_>>() {
            publisher.messages(&o);
        }
    }
    let mut writer = TlogWriter::create(dir.join("bench.tlog"), opts).unwrap();
    let own = MavHeader {
        system_id: 1,
        component_id: cfg.daemon.component_id,
        sequence: 0,
    };

    let mut g = c.benchmark_group("daemon");
    let mut published = 0usize;
    g.bench_function("one_second_of_flight", |b| {
        b.iter_batched_ref(
            || {
                (
                    feed.clone(),
                    publisher.clone(),
                    link_decoder.clone(),
                    FrameDecoder::new(),
                )
            },
            |(f, p, ld, framer)| {
                let mut n = 0usize;
                for r in &second {
                    framer.push(&r.frame);
                    let Some(Decoded::Frame(fr)) = framer.next_frame_final::<MavMessage>() else {
                        panic!("recorded frame does not decode");
                    };
                    let ts = r.timestamp_us;
                    writer.write_raw(ts, &fr.raw).unwrap();
                    let sys = fr.header.system_id as u8;
                    ld.decode(fr.header.component_id, &fr.msg, ts as i64);
                    f.recorded(ts, sys, fr.header.component_id, &fr.msg);
                    for o in f.drain_outputs() {
                        for m in p.messages(&o) {
                            writer.write_raw(ts, &encode_v2(own, &m)).unwrap();
                            n += 1;
                        }
                    }
                }
                writer.flush().unwrap();
                black_box(n)
            },
            criterion::BatchSize::SmallInput,
        )
    });
    {
        // What one pass published (outside the timing).
        let mut f = feed.clone();
        let mut p = publisher.clone();
        for r in &second {
            let sys = r.header.system_id as u8;
            f.recorded(r.timestamp_us, sys, r.header.component_id, &r.message);
            for o in f.drain_outputs().collect::<Vec<_>>() {
                published += p.messages(&o).len();
            }
        }
        println!("messages published per second: {published}");
    }
    g.sample_size(10);
    g.bench_function("replay_20s", |b| {
        b.iter(|| {
            black_box(
                replay::run_records(&cfg, &[], &records)
                    .unwrap()
                    .outputs
                    .len(),
            )
        })
    });
    g.finish();
    drop(writer);
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
