//! Criterion benchmarks of the recording layer, on one simulated second of a daemon
//! recording at nominal rates (200 Hz HIGHRES_IMU, 50 Hz ODOMETRY, 50 Hz SERVO_OUTPUT_RAW,
//! 4 × 50 Hz WHISKER_RAW, 10 Hz AIRFLOW_ESTIMATE: 510 records, ~38 kB):
//!
//! - `record/write_10s_and_close`: serialising and writing ten such seconds with
//!   [`TlogWriter`] to a temporary file, then closing it (flush and fsync): the cost of a
//!   whole small recording, dominated by the disk's sync on a fast CPU.
//! - `record/read_1s`: reading and decoding one second back with [`TlogReader`] (from
//!   memory): the recording layer's share of replay time.
//!
//! `cargo bench --bench record`

use criterion::{criterion_group, criterion_main, Criterion};
use mavlink::MavHeader;
use std::hint::black_box;
use std::time::Duration;
use whiskerd::dialect::*;
use whiskerd::record::{TlogReader, TlogWriter, WriterOptions};

/// One second of messages (record time [µs], message), in time order.
fn one_second() -> Vec<(u64, MavMessage)> {
    let t0 = 1_767_225_600_000_000u64;
    let mut v = Vec::new();
    for k in 0..200u64 {
        let t = k * 5_000;
        v.push((
            t,
            MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
                time_usec: t,
                zacc: -9.81 + k as f32 * 1e-3,
                ..Default::default()
            }),
        ));
        if k % 4 == 0 {
            v.push((
                t,
                MavMessage::ODOMETRY(ODOMETRY_DATA {
                    time_usec: t,
                    x: k as f32 * 0.01,
                    q: [1.0, 0.0, 0.0, 0.0],
                    ..Default::default()
                }),
            ));
            v.push((
                t,
                MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                    time_usec: t as u32,
                    servo1_raw: 1500,
                    servo6_raw: 1500,
                    ..Default::default()
                }),
            ));
            for s in 0..4u8 {
                v.push((
                    t,
                    MavMessage::WHISKER_RAW(WHISKER_RAW_DATA {
                        time_usec: t,
                        sensor_id: s,
                        status: WhiskerStatus::WHISKER_STATUS_OK,
                        bx: 30.0 + k as f32,
                        by: -2.0,
                        bz: 4300.0,
                        temperature: f32::NAN,
                    }),
                ));
            }
        }
        if k % 20 == 0 {
            v.push((
                t,
                MavMessage::AIRFLOW_ESTIMATE(AIRFLOW_ESTIMATE_DATA {
                    time_usec: t,
                    wind_n: 3.0,
                    ..Default::default()
                }),
            ));
        }
    }
    v.into_iter().map(|(t, m)| (t0 + t, m)).collect()
}

fn header(seq: u8) -> MavHeader {
    MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: seq,
    }
}

fn bench(c: &mut Criterion) {
    let msgs = one_second();
    let dir = std::env::temp_dir().join(format!("whiskerd-bench-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("b.tlog");
    let opts = WriterOptions {
        overwrite: true,
        ..Default::default()
    };
    let mut g = c.benchmark_group("record");
    g.measurement_time(Duration::from_secs(3));
    g.bench_function("write_10s_and_close", |b| {
        b.iter(|| {
            let mut w = TlogWriter::create(&path, opts.clone()).unwrap();
            for k in 0..10u64 {
                for (i, (t, m)) in msgs.iter().enumerate() {
                    w.write_message(*t + k * 1_000_000, header(i as u8), m)
                        .unwrap();
                }
            }
            black_box(w.finish().unwrap().bytes)
        })
    });
    // The read benchmark's input: the first second only.
    let mut w = TlogWriter::create(&path, opts.clone()).unwrap();
    for (i, (t, m)) in msgs.iter().enumerate() {
        w.write_message(*t, header(i as u8), m).unwrap();
    }
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(TlogReader::new(&bytes[..]).count(), msgs.len());
    g.bench_function("read_1s", |b| {
        b.iter(|| {
            let n = TlogReader::new(black_box(&bytes[..]))
                .filter_map(Result::ok)
                .count();
            black_box(n)
        })
    });
    g.finish();
    std::fs::remove_dir_all(&dir).unwrap();
}

criterion_group!(benches, bench);
criterion_main!(benches);
