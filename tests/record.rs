//! The recording layer: `.tlog` write/read round trips, rotation, corrupted input, CSV export.

use std::path::{Path, PathBuf};
use std::time::Duration;

use mavlink::{MAVLinkV1MessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};
use whiskerd::dialect::{
    AirflowHealth, AirflowSource, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
    WhiskerStatus, AIRFLOW_ESTIMATE_DATA, HEARTBEAT_DATA, STATUSTEXT_DATA, WHISKER_RAW_DATA,
    WIND_COV_DATA,
};
use whiskerd::record::{export, segment_path, RecordError, TlogReader, TlogWriter, WriterOptions};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("whiskerd-record-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn hdr(seq: u8) -> MavHeader {
    MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: seq,
    }
}

fn raw_msg(i: u32) -> MavMessage {
    MavMessage::WHISKER_RAW(WHISKER_RAW_DATA {
        time_usec: 1_000_000 + i as u64 * 20_000,
        sensor_id: (i % 4) as u8,
        status: WhiskerStatus::WHISKER_STATUS_OK,
        bx: i as f32 * 0.5,
        by: -(i as f32) * 0.25,
        bz: 1000.0 + i as f32,
        temperature: 25.0,
    })
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_HEXAROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn v2_frame(h: MavHeader, m: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(h, m);
    raw.raw_bytes().to_vec()
}

fn read_all(path: &Path) -> (Vec<whiskerd::record::Record>, whiskerd::record::ReadStats) {
    let mut r = TlogReader::open(path).unwrap();
    let recs: Vec<_> = r.by_ref().collect::<Result<_, _>>().unwrap();
    (recs, r.stats().clone())
}

#[test]
fn write_read_round_trip_is_byte_exact() {
    let d = tmpdir("roundtrip");
    let p = d.join("flight.tlog");
    let t0 = 1_765_000_000_000_000u64;
    let mut expected = Vec::new();
    {
        let mut w = TlogWriter::create(&p, WriterOptions::default()).unwrap();
        for i in 0..200u32 {
            let m = if i % 50 == 0 { heartbeat() } else { raw_msg(i) };
            let ts = t0 + i as u64 * 5_000;
            let h = hdr(i as u8);
            w.write_message(ts, h, &m).unwrap();
            expected.push((ts, h, m));
        }
        let s = w.finish().unwrap();
        assert_eq!(s.records, 200);
        assert_eq!(s.segments, vec![p.clone()]);
        assert_eq!(s.bytes, std::fs::metadata(&p).unwrap().len());
    }
    // The file is exactly: BE timestamp + frame, record after record.
    let bytes = std::fs::read(&p).unwrap();
    let mut off = 0;
    for (ts, h, m) in &expected {
        assert_eq!(&bytes[off..off + 8], &ts.to_be_bytes());
        let f = v2_frame(*h, m);
        assert_eq!(&bytes[off + 8..off + 8 + f.len()], &f[..]);
        off += 8 + f.len();
    }
    assert_eq!(off, bytes.len());

    let (recs, stats) = read_all(&p);
    assert!(stats.is_clean(), "{stats:?}");
    assert_eq!(stats.records, 200);
    assert_eq!(recs.len(), 200);
    for (r, (ts, h, m)) in recs.iter().zip(&expected) {
        assert_eq!(r.timestamp_us, *ts);
        assert_eq!(r.header, *h);
        assert_eq!(r.version, MavlinkVersion::V2);
        assert_eq!(&r.message, m);
        assert_eq!(r.message.message_id(), m.message_id());
        assert_eq!(r.frame, v2_frame(*h, m));
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn refuses_to_overwrite_and_rejects_non_frames() {
    let d = tmpdir("exists");
    let p = d.join("a.tlog");
    std::fs::write(&p, b"old").unwrap();
    assert!(matches!(
        TlogWriter::create(&p, WriterOptions::default()),
        Err(RecordError::Exists(_))
    ));
    let mut w = TlogWriter::create(
        &p,
        WriterOptions {
            overwrite: true,
            ..Default::default()
        },
    )
    .unwrap();
    let f = v2_frame(hdr(0), &heartbeat());
    assert!(matches!(
        w.write_raw(1, &f[..f.len() - 1]),
        Err(RecordError::InvalidFrame(_))
    ));
    assert!(matches!(
        w.write_raw(1, &[0x55; 20]),
        Err(RecordError::InvalidFrame(_))
    ));
    assert!(matches!(
        w.write_raw(1, &[]),
        Err(RecordError::InvalidFrame(_))
    ));
    let mut long = f.clone();
    long.push(0);
    assert!(matches!(
        w.write_raw(1, &long),
        Err(RecordError::InvalidFrame(_))
    ));
    // MAVLink 1 cannot carry a project message (id 57400).
    assert!(matches!(
        w.write_message_versioned(1, MavlinkVersion::V1, hdr(0), &raw_msg(1)),
        Err(RecordError::InvalidFrame(_))
    ));
    w.write_raw(7, &f).unwrap();
    let s = w.finish().unwrap();
    assert_eq!(s.records, 1);
    assert_eq!(std::fs::read(&p).unwrap().len(), 8 + f.len());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn rotation_by_size_keeps_every_record_in_order() {
    let d = tmpdir("rotate");
    let p = d.join("log.tlog");
    let rec_len = 8 + v2_frame(hdr(0), &raw_msg(1)).len() as u64; // 46 bytes
    assert_eq!(rec_len, 46);
    let max = 1000u64; // 21 records per segment
    let per_segment = max / rec_len;
    // A stale segment from an earlier run must be skipped, not overwritten.
    std::fs::write(segment_path(&p, 2), b"stale").unwrap();
    let mut w = TlogWriter::create(
        &p,
        WriterOptions {
            max_segment_bytes: Some(max),
            ..Default::default()
        },
    )
    .unwrap();
    let n = 100u32;
    for i in 0..n {
        w.write_message(i as u64, hdr(i as u8), &raw_msg(i))
            .unwrap();
    }
    let s = w.finish().unwrap();
    let expected_segments = (n as u64).div_ceil(per_segment) as usize;
    assert_eq!(s.segments.len(), expected_segments);
    assert_eq!(s.segments[0], p);
    assert_eq!(s.segments[1], d.join("log.1.tlog"));
    assert_eq!(s.segments[2], d.join("log.3.tlog"));
    assert_eq!(std::fs::read(segment_path(&p, 2)).unwrap(), b"stale");
    let mut next = 0u64;
    for (k, seg) in s.segments.iter().enumerate() {
        let len = std::fs::metadata(seg).unwrap().len();
        assert!(len <= max, "{} is {len} bytes", seg.display());
        if k + 1 < s.segments.len() {
            assert_eq!(len, per_segment * rec_len);
        }
        let (recs, stats) = read_all(seg);
        assert!(stats.is_clean());
        for r in recs {
            assert_eq!(r.timestamp_us, next);
            assert_eq!(r.message, raw_msg(next as u32));
            next += 1;
        }
    }
    assert_eq!(next, n as u64);
    // The segments read as one recording.
    let mut r = TlogReader::open_segments(&s.segments).unwrap();
    let all: Vec<_> = r.by_ref().collect::<Result<_, _>>().unwrap();
    assert!(r.stats().is_clean());
    assert_eq!(all.len(), n as usize);
    assert!(all
        .iter()
        .enumerate()
        .all(|(i, rec)| rec.timestamp_us == i as u64));
    // A missing segment is an error naming it, before anything is read.
    let missing = d.join("log.9.tlog");
    let err = TlogReader::open_segments(&[p.clone(), missing.clone()]).unwrap_err();
    assert!(
        matches!(&err, RecordError::Io { path, .. } if *path == missing),
        "{err}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// Flush interval of the flush tests: long enough that two consecutive statements never
/// straddle it on a loaded machine, short enough to keep the test quick.
const FLUSH: Duration = Duration::from_millis(300);

#[test]
fn flush_policy_bounds_loss_and_drop_flushes() {
    let d = tmpdir("flush");
    let p = d.join("f.tlog");
    let mut w = TlogWriter::create(
        &p,
        WriterOptions {
            flush_interval: FLUSH,
            ..Default::default()
        },
    )
    .unwrap();
    let f = v2_frame(hdr(0), &heartbeat());
    let rec = 8 + f.len() as u64;
    w.write_raw(1, &f).unwrap();
    // Buffered: nothing reached the file yet.
    assert_eq!(std::fs::metadata(&p).unwrap().len(), 0);
    assert!(!w.flush_if_due().unwrap());
    std::thread::sleep(FLUSH + Duration::from_millis(50));
    // A timer tick after the interval flushes what is buffered.
    assert!(w.flush_if_due().unwrap());
    assert_eq!(std::fs::metadata(&p).unwrap().len(), rec);
    assert!(!w.flush_if_due().unwrap(), "nothing buffered: no flush");
    // A write after the interval flushes by itself (itself included).
    w.write_raw(2, &f).unwrap();
    std::thread::sleep(FLUSH + Duration::from_millis(50));
    w.write_raw(3, &f).unwrap();
    assert_eq!(std::fs::metadata(&p).unwrap().len(), 3 * rec);
    // An explicit flush.
    w.write_raw(4, &f).unwrap();
    w.flush().unwrap();
    assert_eq!(std::fs::metadata(&p).unwrap().len(), 4 * rec);
    w.write_raw(5, &f).unwrap();
    drop(w); // no finish(): Drop flushes
    let (recs, stats) = read_all(&p);
    assert!(stats.is_clean());
    assert_eq!(
        recs.iter().map(|r| r.timestamp_us).collect::<Vec<_>>(),
        vec![1, 2, 3, 4, 5]
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn crash_loses_only_records_since_the_last_flush() {
    let d = tmpdir("crash");
    let p = d.join("c.tlog");
    let mut w = TlogWriter::create(
        &p,
        WriterOptions {
            flush_interval: FLUSH,
            ..Default::default()
        },
    )
    .unwrap();
    let f = v2_frame(hdr(0), &heartbeat());
    w.write_raw(1, &f).unwrap();
    std::thread::sleep(FLUSH + Duration::from_millis(50));
    w.write_raw(2, &f).unwrap(); // due: 1 and 2 reach the OS
    w.write_raw(3, &f).unwrap(); // within the interval: buffered
                                 // A crash: no Drop, no flush. The OS has everything up to the last flush.
    std::mem::forget(w);
    let (recs, stats) = read_all(&p);
    assert!(stats.is_clean(), "{stats:?}");
    assert_eq!(
        recs.iter().map(|r| r.timestamp_us).collect::<Vec<_>>(),
        vec![1, 2]
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn close_by_reference_loses_nothing_and_refuses_later_writes() {
    let d = tmpdir("close");
    let p = d.join("s.tlog");
    // A flush interval longer than the test: only close() can write the records.
    let mut w = TlogWriter::create(
        &p,
        WriterOptions {
            flush_interval: Duration::from_secs(3600),
            ..Default::default()
        },
    )
    .unwrap();
    for i in 0..50u32 {
        w.write_message(i as u64, hdr(i as u8), &raw_msg(i))
            .unwrap();
    }
    assert_eq!(std::fs::metadata(&p).unwrap().len(), 0);
    let s = w.close().unwrap();
    assert!(w.is_closed());
    assert_eq!(s.records, 50);
    assert_eq!(std::fs::metadata(&p).unwrap().len(), s.bytes);
    assert!(matches!(
        w.write_message(99, hdr(0), &raw_msg(0)),
        Err(RecordError::Closed)
    ));
    assert_eq!(w.close().unwrap(), s, "closing twice is harmless");
    let (recs, stats) = read_all(&p);
    assert!(stats.is_clean());
    assert_eq!(recs.len(), 50);
    assert_eq!(recs[49].message, raw_msg(49));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn corrupted_file_is_read_with_exact_counts() {
    let good: Vec<(u64, MavMessage)> = (0..10).map(|i| (100 + i as u64, raw_msg(i))).collect();
    let rec = |ts: u64, m: &MavMessage, seq: u8| {
        let mut v = ts.to_be_bytes().to_vec();
        v.extend(v2_frame(hdr(seq), m));
        v
    };
    let mut bytes = Vec::new();
    // 0, 1 good
    bytes.extend(rec(good[0].0, &good[0].1, 0));
    bytes.extend(rec(good[1].0, &good[1].1, 1));
    // 37 garbage bytes containing no frame marker
    let garbage: Vec<u8> = (0..37u8).map(|i| i.wrapping_mul(7) & 0x7F).collect();
    bytes.extend(&garbage);
    // 2 good
    bytes.extend(rec(good[2].0, &good[2].1, 2));
    // a record with a flipped payload bit: bad CRC
    let mut bad = rec(good[3].0, &good[3].1, 3);
    let bad_len = bad.len();
    bad[8 + 12] ^= 0x01;
    bytes.extend(&bad);
    // 4 good, then a MAVLink 1 HEARTBEAT (ground-station logs mix them)
    bytes.extend(rec(good[4].0, &good[4].1, 4));
    let mut v1 = MAVLinkV1MessageRaw::new();
    v1.serialize_message(hdr(9), &heartbeat());
    bytes.extend(555u64.to_be_bytes());
    bytes.extend(v1.raw_bytes());
    // a well-formed frame of an id the dialect does not know (CRC unverifiable)
    let mut unknown = v2_frame(hdr(5), &good[5].1);
    unknown[7..10].copy_from_slice(&[0x11, 0x22, 0x33]);
    bytes.extend(777u64.to_be_bytes());
    bytes.extend(&unknown);
    // 5 good
    bytes.extend(rec(good[5].0, &good[5].1, 5));
    // truncated tail: the first 20 bytes of a record
    let tail = rec(good[6].0, &good[6].1, 6);
    bytes.extend(&tail[..20]);

    let mut r = TlogReader::new(&bytes[..]);
    let recs: Vec<_> = r.by_ref().collect::<Result<_, _>>().unwrap();
    let s = r.stats().clone();
    let ts: Vec<u64> = recs.iter().map(|r| r.timestamp_us).collect();
    assert_eq!(ts, vec![100, 101, 102, 104, 555, 105]);
    assert_eq!(recs[4].version, MavlinkVersion::V1);
    assert_eq!(recs[4].message, heartbeat());
    assert_eq!(recs[4].header, hdr(9));
    for (r, i) in recs
        .iter()
        .filter(|r| r.version == MavlinkVersion::V2)
        .zip([0, 1, 2, 4, 5])
    {
        assert_eq!(r.message, good[i].1);
    }
    assert_eq!(s.records, 6);
    assert_eq!(s.frames_ok, 6);
    assert_eq!(s.v1_frames, 1);
    assert_eq!(s.bad_crc, 1);
    assert_eq!(s.unknown_id, 1);
    assert_eq!(s.undecodable, 0);
    assert_eq!(s.resyncs, 3); // garbage, bad CRC, truncated tail
    assert_eq!(s.garbage_bytes, (garbage.len() + bad_len) as u64);
    assert_eq!(s.truncated_tail_bytes, 20);

    // next_raw returns the unknown frame too, flagged as unchecked.
    let mut r = TlogReader::new(&bytes[..]);
    let mut unknown_seen = 0;
    while let Some(raw) = r.next_raw().unwrap() {
        if !raw.crc_checked {
            unknown_seen += 1;
            assert_eq!(raw.message_id, 0x332211);
            assert_eq!(raw.timestamp_us, 777);
            assert_eq!(raw.frame, unknown);
        }
    }
    assert_eq!(unknown_seen, 1);
}

#[test]
fn pure_garbage_and_empty_input_never_panic() {
    let mut r = TlogReader::new(&[][..]);
    assert!(r.next_record().unwrap().is_none());
    assert!(r.stats().is_clean());

    // Pseudo-random bytes with many markers: nothing valid, everything counted.
    let mut x = 0x1234_5678u32;
    let junk: Vec<u8> = (0..200_000)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            if x.is_multiple_of(11) {
                0xFD
            } else {
                (x >> 8) as u8
            }
        })
        .collect();
    let mut r = TlogReader::new(&junk[..]);
    let mut in_records = 0u64;
    while let Some(raw) = r.next_raw().unwrap() {
        in_records += 8 + raw.frame.len() as u64;
    }
    let s = r.stats().clone();
    // Every byte is in a record or counted as skipped.
    assert_eq!(
        in_records + s.garbage_bytes + s.truncated_tail_bytes,
        junk.len() as u64,
        "{s:?}"
    );
    assert!(s.garbage_bytes > 190_000, "{s:?}");
    assert!(s.resyncs >= 1);
    // And the record iterator over the same bytes does not panic either.
    let mut r = TlogReader::new(&junk[..]);
    let decoded = r.by_ref().filter_map(Result::ok).count() as u64;
    assert_eq!(decoded, r.stats().records);
}

#[test]
fn export_writes_one_csv_per_message_type() {
    let d = tmpdir("export");
    let p = d.join("e.tlog");
    let mut w = TlogWriter::create(&p, WriterOptions::default()).unwrap();
    w.write_message(10, hdr(0), &heartbeat()).unwrap();
    w.write_message(20, hdr(1), &raw_msg(3)).unwrap();
    w.write_message(30, hdr(2), &raw_msg(4)).unwrap();
    let est = AIRFLOW_ESTIMATE_DATA {
        time_usec: 30,
        wind_n: 1.5,
        wind_e: -0.1,
        wind_d: f32::NAN,
        airflow_source: AirflowSource::AIRFLOW_SOURCE_WHISKER_MODEL,
        health: AirflowHealth::AIRFLOW_HEALTH_FILTER_OK
            | AirflowHealth::AIRFLOW_HEALTH_CONTACT_DETECTED,
        ..Default::default()
    };
    w.write_message(40, hdr(3), &MavMessage::AIRFLOW_ESTIMATE(est))
        .unwrap();
    let mut text = [0u8; 50];
    text[..14].copy_from_slice(b"contact, \"big\"");
    let st = STATUSTEXT_DATA {
        text: text.into(),
        ..Default::default()
    };
    w.write_message(50, hdr(4), &MavMessage::STATUSTEXT(st))
        .unwrap();
    let wc = WIND_COV_DATA {
        time_usec: 9,
        wind_x: 2.25,
        ..Default::default()
    };
    w.write_message(
        60,
        MavHeader {
            system_id: 7,
            component_id: 1,
            sequence: 5,
        },
        &MavMessage::WIND_COV(wc),
    )
    .unwrap();
    w.finish().unwrap();

    let out = d.join("csv");
    let s = export::run(&p, &out).unwrap();
    assert_eq!(s.skipped, 0);
    assert!(s.read_stats.is_clean());
    assert_eq!(s.rows.get("WHISKER_RAW"), Some(&2));
    assert_eq!(s.files.len(), 5);

    let raw = std::fs::read_to_string(out.join("WHISKER_RAW.csv")).unwrap();
    let lines: Vec<&str> = raw.lines().collect();
    assert_eq!(
        lines[0],
        "timestamp_us,sysid,compid,time_usec,bx,by,bz,temperature,sensor_id,status"
    );
    assert_eq!(lines[1], "20,1,191,1060000,1.5,-0.75,1003,25,3,1");
    assert_eq!(lines[2], "30,1,191,1080000,2,-1,1004,25,0,1");
    assert_eq!(lines.len(), 3);

    let hb = std::fs::read_to_string(out.join("HEARTBEAT.csv")).unwrap();
    assert_eq!(
        hb,
        "timestamp_us,sysid,compid,custom_mode,mavtype,autopilot,base_mode,system_status,mavlink_version\n\
         10,1,191,0,MAV_TYPE_HEXAROTOR,MAV_AUTOPILOT_PX4,1,MAV_STATE_ACTIVE,3\n"
    );

    let e = std::fs::read_to_string(out.join("AIRFLOW_ESTIMATE.csv")).unwrap();
    let lines: Vec<&str> = e.lines().collect();
    let cols: Vec<&str> = lines[0].split(',').collect();
    let vals: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(cols.len(), 3 + 30);
    let get = |c: &str| vals[cols.iter().position(|x| *x == c).unwrap()];
    assert_eq!(get("wind_n"), "1.5");
    assert_eq!(get("wind_e"), "-0.1"); // the f32, not its f64 widening
    assert_eq!(get("wind_d"), "NaN");
    assert_eq!(get("airflow_source"), "AIRFLOW_SOURCE_WHISKER_MODEL");
    assert_eq!(get("health"), "33");

    let st = std::fs::read_to_string(out.join("STATUSTEXT.csv")).unwrap();
    assert!(
        st.starts_with("timestamp_us,sysid,compid,severity,text,id,chunk_seq\n"),
        "{st}"
    );
    assert!(st.contains(",\"contact, \"\"big\"\"\","), "{st}");

    let wc = std::fs::read_to_string(out.join("WIND_COV.csv")).unwrap();
    let l: Vec<&str> = wc.lines().collect();
    assert_eq!(l[0].split(',').nth(4), Some("wind_x"));
    assert!(l[1].starts_with("60,7,1,9,2.25,"), "{wc}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn cli_export_command() {
    let d = tmpdir("cli");
    let p = d.join("c.tlog");
    let mut w = TlogWriter::create(&p, WriterOptions::default()).unwrap();
    w.write_message(10, hdr(0), &heartbeat()).unwrap();
    for i in 0..3u32 {
        w.write_message(20 + i as u64, hdr(1 + i as u8), &raw_msg(i))
            .unwrap();
    }
    w.finish().unwrap();
    // Corrupt the tail: the export still succeeds and reports the skipped bytes.
    let mut f = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
    std::io::Write::write_all(&mut f, &[0xAB; 5]).unwrap();
    drop(f);
    let out = d.join("csv");
    let bin = env!("CARGO_BIN_EXE_whiskerd");
    let o = std::process::Command::new(bin)
        .args([
            "export",
            p.to_str().unwrap(),
            "--csv",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("WHISKER_RAW.csv: 3 rows"), "{stdout}");
    assert!(stdout.contains("HEARTBEAT.csv: 1 rows"), "{stdout}");
    assert!(stdout.contains(": 4 records;"), "{stdout}");
    assert!(stdout.contains("5 truncated tail bytes"), "{stdout}");
    let csv = std::fs::read_to_string(out.join("WHISKER_RAW.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4);
    // Wrong arguments: a usage error, not a panic.
    let o = std::process::Command::new(bin)
        .args(["export", p.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr)
        .contains("Usage: whiskerd export --csv <DIR> <FILE.tlog>"));
    // A missing input file: a clear error naming it.
    let o = std::process::Command::new(bin)
        .args([
            "export",
            d.join("nope.tlog").to_str().unwrap(),
            "--csv",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope.tlog"));
    std::fs::remove_dir_all(&d).unwrap();
}
