//! The project's MAVLink dialect (`mavlink/whisker.xml`): round trips, byte-exact frames
//! computed independently of the generated code, and message-id uniqueness against every
//! dialect the `mavlink` crate ships.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use mavlink::{MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, MessageData};
use whiskerd::dialect::{
    AirflowHealth, AirflowSource, MavMessage, WhiskerStatus, AIRFLOW_ESTIMATE_DATA,
    PROJECT_MESSAGE_IDS, WHISKER_RAW_DATA, WHISKER_SIM_TRUTH_DATA,
};

// ---------------------------------------------------------------------------------------------
// An independent, minimal reading of MAVLink XML and the MAVLink 2 wire format.
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct XmlField {
    ty: String,
    name: String,
    array_len: Option<u8>,
    extension: bool,
}

#[derive(Debug, Clone)]
struct XmlMessage {
    id: u32,
    name: String,
    fields: Vec<XmlField>,
}

fn attr(tag: &str, key: &str) -> Option<String> {
    let pat = format!("{key}=\"");
    let start = tag.find(&pat)? + pat.len();
    let end = tag[start..].find('"')? + start;
    Some(tag[start..end].to_string())
}

/// Every `<message>` of one XML file (not following includes).
fn parse_messages(xml: &str) -> Vec<XmlMessage> {
    let mut out = Vec::new();
    let mut rest = xml;
    while let Some(pos) = rest.find("<message ") {
        let block_end = rest[pos..]
            .find("</message>")
            .expect("unterminated <message>")
            + pos;
        let block = &rest[pos..block_end];
        let head_end = block.find('>').unwrap();
        let head = &block[..head_end];
        let id: u32 = attr(head, "id").unwrap().trim().parse().unwrap();
        let name = attr(head, "name").unwrap();
        let mut fields = Vec::new();
        let mut extension = false;
        let mut body = &block[head_end..];
        loop {
            let next_field = body.find("<field ");
            let next_ext = body.find("<extensions");
            match (next_field, next_ext) {
                (Some(f), Some(e)) if e < f => {
                    extension = true;
                    body = &body[e + 1..];
                }
                (None, Some(_)) => break,
                (Some(f), _) => {
                    let tag_end = body[f..].find('>').unwrap() + f;
                    let tag = &body[f..tag_end];
                    let raw_ty = attr(tag, "type").unwrap();
                    let (ty, array_len) = match raw_ty.find('[') {
                        Some(b) => (
                            raw_ty[..b].to_string(),
                            Some(raw_ty[b + 1..raw_ty.len() - 1].parse().unwrap()),
                        ),
                        None => (raw_ty.clone(), None),
                    };
                    let ty = if ty == "uint8_t_mavlink_version" {
                        "uint8_t".into()
                    } else {
                        ty
                    };
                    fields.push(XmlField {
                        ty,
                        name: attr(tag, "name").unwrap(),
                        array_len,
                        extension,
                    });
                    body = &body[tag_end..];
                }
                (None, None) => break,
            }
        }
        out.push(XmlMessage { id, name, fields });
        rest = &rest[block_end..];
    }
    out
}

fn type_size(ty: &str) -> usize {
    match ty {
        "uint64_t" | "int64_t" | "double" => 8,
        "uint32_t" | "int32_t" | "float" => 4,
        "uint16_t" | "int16_t" => 2,
        "uint8_t" | "int8_t" | "char" => 1,
        other => panic!("unknown MAVLink type {other}"),
    }
}

/// Wire order: base fields sorted by element size, largest first (stable), then extensions.
fn wire_order(msg: &XmlMessage) -> Vec<XmlField> {
    let mut base: Vec<XmlField> = msg
        .fields
        .iter()
        .filter(|f| !f.extension)
        .cloned()
        .collect();
    base.sort_by_key(|f| std::cmp::Reverse(type_size(&f.ty)));
    base.extend(msg.fields.iter().filter(|f| f.extension).cloned());
    base
}

/// CRC-16/MCRF4XX ("X.25" in the MAVLink docs), as the protocol specifies it.
fn x25(bytes: &[u8], mut crc: u16) -> u16 {
    for &b in bytes {
        let mut tmp = b ^ (crc & 0xff) as u8;
        tmp ^= tmp << 4;
        let t = tmp as u16;
        crc = (crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4);
    }
    crc
}

fn crc_extra(msg: &XmlMessage) -> u8 {
    let mut crc = x25(format!("{} ", msg.name).as_bytes(), 0xffff);
    for f in wire_order(msg).iter().filter(|f| !f.extension) {
        crc = x25(format!("{} ", f.ty).as_bytes(), crc);
        crc = x25(format!("{} ", f.name).as_bytes(), crc);
        if let Some(n) = f.array_len {
            crc = x25(&[n], crc);
        }
    }
    ((crc & 0xff) ^ (crc >> 8)) as u8
}

/// Packs a payload from field values given by name (arrays as `name[i]`), little endian.
fn pack_payload(msg: &XmlMessage, values: &BTreeMap<String, f64>) -> Vec<u8> {
    let mut out = Vec::new();
    for f in wire_order(msg) {
        let n = f.array_len.unwrap_or(1) as usize;
        for i in 0..n {
            let key = if f.array_len.is_some() {
                format!("{}[{i}]", f.name)
            } else {
                f.name.clone()
            };
            let v = *values
                .get(&key)
                .unwrap_or_else(|| panic!("no value for {key}"));
            match f.ty.as_str() {
                "uint64_t" => out.extend_from_slice(&(v as u64).to_le_bytes()),
                "uint32_t" => out.extend_from_slice(&(v as u32).to_le_bytes()),
                "uint16_t" => out.extend_from_slice(&(v as u16).to_le_bytes()),
                "uint8_t" => out.push(v as u8),
                "float" => out.extend_from_slice(&(v as f32).to_le_bytes()),
                "double" => out.extend_from_slice(&v.to_le_bytes()),
                other => panic!("type {other} not needed by the project messages"),
            }
        }
    }
    // MAVLink 2 truncates trailing zero bytes of the payload (keeping at least one byte).
    while out.len() > 1 && *out.last().unwrap() == 0 {
        out.pop();
    }
    out
}

fn frame_v2(msg: &XmlMessage, seq: u8, sysid: u8, compid: u8, payload: &[u8]) -> Vec<u8> {
    let id = msg.id.to_le_bytes();
    let mut f = vec![
        0xFD,
        payload.len() as u8,
        0,
        0,
        seq,
        sysid,
        compid,
        id[0],
        id[1],
        id[2],
    ];
    f.extend_from_slice(payload);
    let crc = x25(&[crc_extra(msg)], x25(&f[1..], 0xffff));
    f.extend_from_slice(&crc.to_le_bytes());
    f
}

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn project_xml() -> Vec<XmlMessage> {
    let xml = std::fs::read_to_string(manifest_dir().join("mavlink/whisker.xml")).unwrap();
    parse_messages(&xml)
}

fn xml_msg(name: &str) -> XmlMessage {
    project_xml().into_iter().find(|m| m.name == name).unwrap()
}

fn serialize_v2(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, msg);
    raw.raw_bytes().to_vec()
}

fn header() -> MavHeader {
    MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: 7,
    }
}

// ---------------------------------------------------------------------------------------------
// Sample messages with known, non-trivial field values.
// ---------------------------------------------------------------------------------------------

fn sample_raw() -> (WHISKER_RAW_DATA, BTreeMap<String, f64>) {
    let m = WHISKER_RAW_DATA {
        time_usec: 1_765_000_000_123_456,
        sensor_id: 3,
        status: WhiskerStatus::WHISKER_STATUS_OK | WhiskerStatus::WHISKER_STATUS_RESET_SEEN,
        bx: -12.5,
        by: 40.25,
        bz: -1500.75,
        temperature: 31.5,
    };
    let v = [
        ("time_usec", 1_765_000_000_123_456.0),
        ("sensor_id", 3.0),
        ("status", 17.0),
        ("bx", -12.5),
        ("by", 40.25),
        ("bz", -1500.75),
        ("temperature", 31.5),
    ];
    (m, v.iter().map(|(k, x)| (k.to_string(), *x)).collect())
}

fn sample_estimate() -> (AIRFLOW_ESTIMATE_DATA, BTreeMap<String, f64>) {
    let names = [
        "wind_n",
        "wind_e",
        "wind_d",
        "wind_var_n",
        "wind_var_e",
        "wind_var_d",
        "v_air_x",
        "v_air_y",
        "v_air_z",
        "v_air_var_x",
        "v_air_var_y",
        "v_air_var_z",
        "f_drag_n",
        "f_drag_e",
        "f_drag_d",
        "f_drag_var_n",
        "f_drag_var_e",
        "f_drag_var_d",
        "f_touch_n",
        "f_touch_e",
        "f_touch_d",
        "f_touch_var_n",
        "f_touch_var_e",
        "f_touch_var_d",
        "f_ext_n",
        "f_ext_e",
        "f_ext_d",
    ];
    let mut v: BTreeMap<String, f64> = BTreeMap::new();
    for (i, n) in names.iter().enumerate() {
        // Exactly representable in f32, distinct, with both signs.
        v.insert(
            n.to_string(),
            (i as f64 + 1.0) * 0.25 * if i % 2 == 0 { 1.0 } else { -1.0 },
        );
    }
    v.insert("time_usec".into(), 1_765_000_000_500_000.0);
    v.insert("airflow_source".into(), 2.0);
    let health = AirflowHealth::AIRFLOW_HEALTH_FILTER_OK
        | AirflowHealth::AIRFLOW_HEALTH_CONTACT_DETECTED
        | AirflowHealth::AIRFLOW_HEALTH_SENSOR_7_FAILED;
    v.insert("health".into(), health.bits() as f64);
    let g = |n: &str| v[n] as f32;
    let m = AIRFLOW_ESTIMATE_DATA {
        time_usec: 1_765_000_000_500_000,
        wind_n: g("wind_n"),
        wind_e: g("wind_e"),
        wind_d: g("wind_d"),
        wind_var_n: g("wind_var_n"),
        wind_var_e: g("wind_var_e"),
        wind_var_d: g("wind_var_d"),
        v_air_x: g("v_air_x"),
        v_air_y: g("v_air_y"),
        v_air_z: g("v_air_z"),
        v_air_var_x: g("v_air_var_x"),
        v_air_var_y: g("v_air_var_y"),
        v_air_var_z: g("v_air_var_z"),
        f_drag_n: g("f_drag_n"),
        f_drag_e: g("f_drag_e"),
        f_drag_d: g("f_drag_d"),
        f_drag_var_n: g("f_drag_var_n"),
        f_drag_var_e: g("f_drag_var_e"),
        f_drag_var_d: g("f_drag_var_d"),
        f_touch_n: g("f_touch_n"),
        f_touch_e: g("f_touch_e"),
        f_touch_d: g("f_touch_d"),
        f_touch_var_n: g("f_touch_var_n"),
        f_touch_var_e: g("f_touch_var_e"),
        f_touch_var_d: g("f_touch_var_d"),
        f_ext_n: g("f_ext_n"),
        f_ext_e: g("f_ext_e"),
        f_ext_d: g("f_ext_d"),
        airflow_source: AirflowSource::AIRFLOW_SOURCE_LSTM,
        health,
    };
    (m, v)
}

fn sample_truth() -> (WHISKER_SIM_TRUTH_DATA, BTreeMap<String, f64>) {
    let scalars = [
        ("time_usec", 1_765_000_001_000_000.0),
        ("wind_n", 3.5),
        ("wind_e", -1.25),
        ("wind_d", 0.5),
        ("v_air_x", -2.0),
        ("v_air_y", 0.75),
        ("v_air_z", -0.125),
        ("f_drag_n", 0.375),
        ("f_drag_e", -0.0625),
        ("f_drag_d", 0.03125),
        ("f_touch_n", 4.0),
        ("f_touch_e", 0.0),
        ("f_touch_d", -0.5),
        ("x", 10.5),
        ("y", -3.25),
        ("z", -1.5),
        ("vx", 2.5),
        ("vy", -0.25),
        ("vz", 0.125),
        ("q[0]", 0.5),
        ("q[1]", -0.5),
        ("q[2]", 0.5),
        ("q[3]", -0.5),
        ("rollspeed", 0.0078125),
        ("pitchspeed", -0.015625),
        ("yawspeed", 1.5),
        ("thrust_total", 24.5),
    ];
    let v: BTreeMap<String, f64> = scalars.iter().map(|(k, x)| (k.to_string(), *x)).collect();
    let g = |n: &str| v[n] as f32;
    let m = WHISKER_SIM_TRUTH_DATA {
        time_usec: 1_765_000_001_000_000,
        wind_n: g("wind_n"),
        wind_e: g("wind_e"),
        wind_d: g("wind_d"),
        v_air_x: g("v_air_x"),
        v_air_y: g("v_air_y"),
        v_air_z: g("v_air_z"),
        f_drag_n: g("f_drag_n"),
        f_drag_e: g("f_drag_e"),
        f_drag_d: g("f_drag_d"),
        f_touch_n: g("f_touch_n"),
        f_touch_e: g("f_touch_e"),
        f_touch_d: g("f_touch_d"),
        x: g("x"),
        y: g("y"),
        z: g("z"),
        vx: g("vx"),
        vy: g("vy"),
        vz: g("vz"),
        q: [g("q[0]"), g("q[1]"), g("q[2]"), g("q[3]")],
        rollspeed: g("rollspeed"),
        pitchspeed: g("pitchspeed"),
        yawspeed: g("yawspeed"),
        thrust_total: g("thrust_total"),
    };
    (m, v)
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[test]
fn crc_extra_matches_an_independent_computation() {
    // Sanity of the test's own CRC against a published value: HEARTBEAT's CRC_EXTRA is 50.
    let common = std::fs::read_to_string(manifest_dir().join("mavlink/minimal.xml")).unwrap();
    let hb = parse_messages(&common)
        .into_iter()
        .find(|m| m.name == "HEARTBEAT")
        .unwrap();
    assert_eq!(crc_extra(&hb), 50);
    // CRC-16/MCRF4XX check value for "123456789" is 0x6F91.
    assert_eq!(x25(b"123456789", 0xffff), 0x6F91);

    assert_eq!(
        WHISKER_RAW_DATA::EXTRA_CRC,
        crc_extra(&xml_msg("WHISKER_RAW"))
    );
    assert_eq!(
        AIRFLOW_ESTIMATE_DATA::EXTRA_CRC,
        crc_extra(&xml_msg("AIRFLOW_ESTIMATE"))
    );
    assert_eq!(
        WHISKER_SIM_TRUTH_DATA::EXTRA_CRC,
        crc_extra(&xml_msg("WHISKER_SIM_TRUTH"))
    );
}

#[test]
fn whisker_raw_frame_is_byte_exact() {
    let (m, values) = sample_raw();
    let xml = xml_msg("WHISKER_RAW");
    let expected = frame_v2(&xml, 7, 1, 191, &pack_payload(&xml, &values));
    let got = serialize_v2(header(), &MavMessage::WHISKER_RAW(m));
    assert_eq!(got, expected);
    // 10-byte header + 26-byte payload + CRC.
    assert_eq!(got.len(), 10 + 26 + 2);
}

#[test]
fn airflow_estimate_frame_is_byte_exact() {
    let (m, values) = sample_estimate();
    let xml = xml_msg("AIRFLOW_ESTIMATE");
    let expected = frame_v2(&xml, 7, 1, 191, &pack_payload(&xml, &values));
    assert_eq!(
        serialize_v2(header(), &MavMessage::AIRFLOW_ESTIMATE(m)),
        expected
    );
}

#[test]
fn sim_truth_frame_is_byte_exact() {
    let (m, values) = sample_truth();
    let xml = xml_msg("WHISKER_SIM_TRUTH");
    let expected = frame_v2(&xml, 7, 1, 191, &pack_payload(&xml, &values));
    assert_eq!(
        serialize_v2(header(), &MavMessage::WHISKER_SIM_TRUTH(m)),
        expected
    );
}

#[test]
fn trailing_zero_truncation_round_trips() {
    // A payload whose last wire bytes are zero is truncated on the wire and restored on parse.
    let (mut m, mut values) = sample_raw();
    m.sensor_id = 0;
    m.status = WhiskerStatus::empty();
    values.insert("sensor_id".into(), 0.0);
    values.insert("status".into(), 0.0);
    let xml = xml_msg("WHISKER_RAW");
    let payload = pack_payload(&xml, &values);
    assert_eq!(payload.len(), 24);
    let frame = serialize_v2(header(), &MavMessage::WHISKER_RAW(m.clone()));
    assert_eq!(frame, frame_v2(&xml, 7, 1, 191, &payload));
    let parsed = MavMessage::parse(MavlinkVersion::V2, 57400, &frame[10..10 + 24]).unwrap();
    assert_eq!(parsed, MavMessage::WHISKER_RAW(m));
}

#[test]
fn every_project_message_round_trips() {
    let msgs = [
        MavMessage::WHISKER_RAW(sample_raw().0),
        MavMessage::AIRFLOW_ESTIMATE(sample_estimate().0),
        MavMessage::WHISKER_SIM_TRUTH(sample_truth().0),
    ];
    for msg in msgs {
        let frame = serialize_v2(header(), &msg);
        let raw = {
            let mut r = MAVLinkV2MessageRaw::new();
            r.as_mut_slice()[..frame.len()].copy_from_slice(&frame);
            r
        };
        assert!(raw.has_valid_crc::<MavMessage>(), "{}", msg.message_name());
        assert_eq!(raw.message_id(), msg.message_id());
        assert_eq!(raw.system_id(), 1);
        assert_eq!(raw.component_id(), 191);
        let parsed =
            MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload()).unwrap();
        assert_eq!(parsed, msg);
        // A flipped payload bit must break the CRC.
        let mut bad = raw;
        bad.as_mut_slice()[12] ^= 0x10;
        assert!(!bad.has_valid_crc::<MavMessage>());
    }
}

#[test]
fn project_messages_are_mavlink2_only_and_known_by_name() {
    for (name, id) in [
        ("WHISKER_RAW", 57400),
        ("AIRFLOW_ESTIMATE", 57401),
        ("WHISKER_SIM_TRUTH", 57402),
        ("WHISKERD_TIMELINE", 57403),
    ] {
        assert_eq!(MavMessage::message_id_from_name(name), Some(id));
        assert!(MavMessage::all_ids().contains(&id));
        assert!(id > 255 && id < (1 << 24));
    }
    assert_eq!(
        PROJECT_MESSAGE_IDS.iter().copied().collect::<BTreeSet<_>>(),
        project_xml().iter().map(|m| m.id).collect::<BTreeSet<_>>()
    );
}

#[test]
fn the_included_dialects_are_all_there() {
    // ardupilotmega (WIND, #168), common (WIND_COV, ODOMETRY), minimal (HEARTBEAT) and an
    // extension field (ODOMETRY.quality) must be part of the generated dialect.
    for name in [
        "HEARTBEAT",
        "WIND_COV",
        "WIND",
        "DEBUG_VECT",
        "ODOMETRY",
        "SERVO_OUTPUT_RAW",
    ] {
        assert!(MavMessage::message_id_from_name(name).is_some(), "{name}");
    }
    let odo = whiskerd::dialect::ODOMETRY_DATA {
        quality: 77,
        ..Default::default()
    };
    let frame = serialize_v2(header(), &MavMessage::ODOMETRY(odo));
    let parsed = MavMessage::parse(MavlinkVersion::V2, 331, &frame[10..frame.len() - 2]).unwrap();
    match parsed {
        MavMessage::ODOMETRY(o) => assert_eq!(o.quality, 77),
        other => panic!("{other:?}"),
    }
}

/// Directory of the XMLs the `mavlink` crate (0.21) ships, found through `cargo metadata`.
fn crate_definitions_dir() -> PathBuf {
    let rustc = std::process::Command::new("rustc")
        .arg("-vV")
        .output()
        .expect("run rustc -vV");
    let rustc = String::from_utf8(rustc.stdout).unwrap();
    let host = rustc
        .lines()
        .find_map(|l| l.strip_prefix("host: "))
        .expect("host triple")
        .to_string();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--offline",
            "--filter-platform",
            &host,
        ])
        .current_dir(manifest_dir())
        .output()
        .expect("run cargo metadata");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let pkg = meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "mavlink")
        .expect("mavlink package in cargo metadata");
    assert!(pkg["version"].as_str().unwrap().starts_with("0.21."));
    let manifest = Path::new(pkg["manifest_path"].as_str().unwrap());
    manifest
        .parent()
        .unwrap()
        .join("mavlink/message_definitions/v1.0")
}

fn ids_in_dir(dir: &Path) -> BTreeMap<String, Vec<(u32, String)>> {
    let mut out = BTreeMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "xml") {
            let xml = std::fs::read_to_string(&path).unwrap();
            let file = path.file_name().unwrap().to_string_lossy().to_string();
            out.insert(
                file,
                parse_messages(&xml)
                    .into_iter()
                    .map(|m| (m.id, m.name))
                    .collect(),
            );
        }
    }
    out
}

#[test]
fn project_ids_collide_with_no_shipped_dialect() {
    let ours: BTreeSet<u32> = project_xml().iter().map(|m| m.id).collect();
    assert_eq!(ours.len(), 4);

    // Every dialect the mavlink crate ships (all.xml, development.xml, test dialects, ...).
    let shipped = ids_in_dir(&crate_definitions_dir());
    assert!(shipped.len() >= 15, "found only {:?}", shipped.keys());
    let mut total = 0;
    for (file, msgs) in &shipped {
        for (id, name) in msgs {
            total += 1;
            assert!(
                !ours.contains(id),
                "id {id} of the project collides with {name} in {file}"
            );
        }
    }
    assert!(total > 300, "scanned only {total} messages");

    // The vendored include chain: no id used by two different messages (the same message
    // may be repeated: standard.xml and common.xml both define AUTOPILOT_VERSION).
    let vendored = ids_in_dir(&manifest_dir().join("mavlink"));
    let mut seen: BTreeMap<u32, (String, String)> = BTreeMap::new();
    for (file, msgs) in &vendored {
        for (id, name) in msgs {
            if let Some((prev, prev_file)) = seen.insert(*id, (name.clone(), file.clone())) {
                assert_eq!(
                    &prev, name,
                    "id {id} used by {prev} ({prev_file}) and {name} ({file})"
                );
            }
            assert!(*id < (1 << 24));
            assert_eq!(ours.contains(id), file == "whisker.xml", "{name} ({file})");
        }
    }
    assert_eq!(vendored.len(), 10, "{:?}", vendored.keys());
}
