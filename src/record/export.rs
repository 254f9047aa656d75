//! `whiskerd export FILE.tlog --csv DIR`: one CSV file per message type, for pandas and
//! PlotJuggler users.
//!
//! Each `DIR/<MESSAGE_NAME>.csv` has the columns `timestamp_us,sysid,compid` followed by the
//! message's fields in MAVLink wire order (as the generated structs declare them). Arrays are
//! flattened to `name_0 .. name_n`; enum fields hold the entry name (`MAV_TYPE_QUADROTOR`);
//! bitmask fields hold the numeric bits; `char[]` fields the text. Floats are written in the
//! shortest form that reads back to the same value (`NaN`, `inf`, `-inf` for non-finite).
//! The cells come from the generated messages' serde implementation, so every message of the
//! dialect is exported without a per-message table.

use std::collections::BTreeMap;
use std::fmt::Display;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use mavlink::Message;
use serde::ser::{self, Serialize};

use super::{ReadStats, RecordError, TlogReader};
use crate::dialect::MavMessage;

/// What an export produced.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ExportSummary {
    /// Rows written per message name.
    pub rows: BTreeMap<String, u64>,
    /// The CSV files written.
    pub files: Vec<PathBuf>,
    /// Messages that could not be flattened (e.g. non-UTF-8 text), skipped and counted.
    pub skipped: u64,
    /// What the reader skipped in the input.
    pub read_stats: ReadStats,
}

/// Exports every record of `input` into `out_dir` (created if missing), one CSV per message.
pub fn run(input: &Path, out_dir: &Path) -> Result<ExportSummary, RecordError> {
    std::fs::create_dir_all(out_dir).map_err(|e| RecordError::io(out_dir, e))?;
    let mut reader = TlogReader::open(input)?;
    let mut writers: BTreeMap<&'static str, (PathBuf, usize, BufWriter<File>)> = BTreeMap::new();
    let mut summary = ExportSummary::default();
    while let Some(rec) = reader.next_record()? {
        let name = rec.message.message_name();
        let cells = match flatten(&rec.message) {
            Ok(c) => c,
            Err(e) => {
                summary.skipped += 1;
                tracing::warn!(message = name, error = %e, "export: message skipped");
                continue;
            }
        };
        if !writers.contains_key(name) {
            let path = out_dir.join(format!("{name}.csv"));
            let file = File::create(&path).map_err(|e| RecordError::io(&path, e))?;
            let mut w = BufWriter::new(file);
            let mut line = String::from("timestamp_us,sysid,compid");
            for (col, _) in &cells {
                line.push(',');
                push_cell(&mut line, col);
            }
            line.push('\n');
            w.write_all(line.as_bytes())
                .map_err(|e| RecordError::io(&path, e))?;
            writers.insert(name, (path, cells.len(), w));
        }
        let (path, ncols, w) = writers.get_mut(name).expect("inserted above");
        if cells.len() != *ncols {
            summary.skipped += 1;
            tracing::warn!(message = name, "export: column count changed, row skipped");
            continue;
        }
        let mut line = format!(
            "{},{},{}",
            rec.timestamp_us, rec.header.system_id, rec.header.component_id
        );
        for (_, v) in &cells {
            line.push(',');
            push_cell(&mut line, v);
        }
        line.push('\n');
        w.write_all(line.as_bytes())
            .map_err(|e| RecordError::io(path.as_path(), e))?;
        *summary.rows.entry(name.to_string()).or_default() += 1;
    }
    for (_, (path, _, mut w)) in writers {
        w.flush().map_err(|e| RecordError::io(&path, e))?;
        summary.files.push(path);
    }
    summary.read_stats = reader.stats().clone();
    Ok(summary)
}

/// Appends one CSV cell, quoted when needed (RFC 4180).
fn push_cell(line: &mut String, cell: &str) {
    if cell.contains([',', '"', '\n', '\r']) {
        line.push('"');
        line.push_str(&cell.replace('"', "\"\""));
        line.push('"');
    } else {
        line.push_str(cell);
    }
}

/// The (column, cell) pairs of one message, in field order.
pub fn flatten(msg: &MavMessage) -> Result<Vec<(String, String)>, RecordError> {
    let mut f = Flattener {
        cells: Vec::new(),
        prefix: String::new(),
    };
    msg.serialize(&mut f).map_err(|e| RecordError::Export {
        message: msg.message_name().to_string(),
        reason: e.0,
    })?;
    Ok(f.cells)
}

#[derive(Debug)]
struct FlattenError(String);

impl Display for FlattenError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for FlattenError {}

impl ser::Error for FlattenError {
    fn custom<T: Display>(msg: T) -> Self {
        Self(msg.to_string())
    }
}

/// A serde serializer that turns a (nested) value into flat named cells.
struct Flattener {
    cells: Vec<(String, String)>,
    prefix: String,
}

impl Flattener {
    fn leaf(&mut self, v: String) -> Result<(), FlattenError> {
        self.cells.push((self.prefix.clone(), v));
        Ok(())
    }

    /// Serialises `value` under `name` (a field or an array index).
    fn nested<T: ?Sized + Serialize>(&mut self, name: &str, value: &T) -> Result<(), FlattenError> {
        let saved = self.prefix.clone();
        if name == "type" {
            // serde's internal tag: the message name at the top level (skipped, it is the
            // file name), the entry name of an enum field below it (the field's value).
            if saved.is_empty() {
                return Ok(());
            }
        } else if !saved.is_empty() {
            self.prefix.push('.');
            self.prefix.push_str(name);
        } else {
            self.prefix.push_str(name);
        }
        let r = value.serialize(&mut *self);
        self.prefix = saved;
        r
    }

    fn element<T: ?Sized + Serialize>(
        &mut self,
        index: usize,
        value: &T,
    ) -> Result<(), FlattenError> {
        let saved = self.prefix.clone();
        self.prefix = format!("{saved}_{index}");
        let r = value.serialize(&mut *self);
        self.prefix = saved;
        r
    }
}

fn float32(v: f32) -> String {
    if v.is_nan() {
        "NaN".into()
    } else {
        v.to_string()
    }
}

fn float64(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else {
        v.to_string()
    }
}

/// Sequence/tuple state: the next index.
struct Seq<'a> {
    f: &'a mut Flattener,
    i: usize,
}

impl<'a> ser::Serializer for &'a mut Flattener {
    type Ok = ();
    type Error = FlattenError;
    type SerializeSeq = Seq<'a>;
    type SerializeTuple = Seq<'a>;
    type SerializeTupleStruct = Seq<'a>;
    type SerializeTupleVariant = Seq<'a>;
    type SerializeMap = MapState<'a>;
    type SerializeStruct = Self;
    type SerializeStructVariant = Self;

    fn is_human_readable(&self) -> bool {
        // Bitmasks (bitflags) then serialise as their numeric bits, which plot.
        false
    }

    fn serialize_bool(self, v: bool) -> Result<(), FlattenError> {
        self.leaf(if v { "1" } else { "0" }.into())
    }
    fn serialize_i8(self, v: i8) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_i16(self, v: i16) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_i32(self, v: i32) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_i64(self, v: i64) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_u8(self, v: u8) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_u16(self, v: u16) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_u32(self, v: u32) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_u64(self, v: u64) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_f32(self, v: f32) -> Result<(), FlattenError> {
        self.leaf(float32(v))
    }
    fn serialize_f64(self, v: f64) -> Result<(), FlattenError> {
        self.leaf(float64(v))
    }
    fn serialize_char(self, v: char) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_str(self, v: &str) -> Result<(), FlattenError> {
        self.leaf(v.to_string())
    }
    fn serialize_bytes(self, v: &[u8]) -> Result<(), FlattenError> {
        for (i, b) in v.iter().enumerate() {
            self.element(i, b)?;
        }
        Ok(())
    }
    fn serialize_none(self) -> Result<(), FlattenError> {
        self.leaf(String::new())
    }
    fn serialize_some<T: ?Sized + Serialize>(self, value: &T) -> Result<(), FlattenError> {
        value.serialize(self)
    }
    fn serialize_unit(self) -> Result<(), FlattenError> {
        self.leaf(String::new())
    }
    fn serialize_unit_struct(self, _name: &'static str) -> Result<(), FlattenError> {
        self.leaf(String::new())
    }
    fn serialize_unit_variant(
        self,
        _name: &'static str,
        _index: u32,
        variant: &'static str,
    ) -> Result<(), FlattenError> {
        self.leaf(variant.to_string())
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _name: &'static str,
        value: &T,
    ) -> Result<(), FlattenError> {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _name: &'static str,
        _index: u32,
        variant: &'static str,
        value: &T,
    ) -> Result<(), FlattenError> {
        self.nested(variant, value)
    }
    fn serialize_seq(self, _len: Option<usize>) -> Result<Seq<'a>, FlattenError> {
        Ok(Seq { f: self, i: 0 })
    }
    fn serialize_tuple(self, _len: usize) -> Result<Seq<'a>, FlattenError> {
        Ok(Seq { f: self, i: 0 })
    }
    fn serialize_tuple_struct(
        self,
        _name: &'static str,
        _len: usize,
    ) -> Result<Seq<'a>, FlattenError> {
        Ok(Seq { f: self, i: 0 })
    }
    fn serialize_tuple_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Seq<'a>, FlattenError> {
        Ok(Seq { f: self, i: 0 })
    }
    fn serialize_map(self, _len: Option<usize>) -> Result<MapState<'a>, FlattenError> {
        Ok(MapState { f: self, key: None })
    }
    fn serialize_struct(self, _name: &'static str, _len: usize) -> Result<Self, FlattenError> {
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _name: &'static str,
        _index: u32,
        _variant: &'static str,
        _len: usize,
    ) -> Result<Self, FlattenError> {
        Ok(self)
    }
}

impl ser::SerializeStruct for &mut Flattener {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), FlattenError> {
        self.nested(key, value)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}

impl ser::SerializeStructVariant for &mut Flattener {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        value: &T,
    ) -> Result<(), FlattenError> {
        self.nested(key, value)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}

impl Seq<'_> {
    fn push<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), FlattenError> {
        let i = self.i;
        self.i += 1;
        self.f.element(i, value)
    }
}

impl ser::SerializeSeq for Seq<'_> {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), FlattenError> {
        self.push(value)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}

impl ser::SerializeTuple for Seq<'_> {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), FlattenError> {
        self.push(value)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}

impl ser::SerializeTupleStruct for Seq<'_> {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_field<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), FlattenError> {
        self.push(value)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}

impl ser::SerializeTupleVariant for Seq<'_> {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_field<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), FlattenError> {
        self.push(value)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}

/// Map state: keys become column names.
struct MapState<'a> {
    f: &'a mut Flattener,
    key: Option<String>,
}

impl ser::SerializeMap for MapState<'_> {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_key<T: ?Sized + Serialize>(&mut self, key: &T) -> Result<(), FlattenError> {
        let mut k = Flattener {
            cells: Vec::new(),
            prefix: String::new(),
        };
        key.serialize(&mut k)?;
        self.key = Some(
            k.cells
                .into_iter()
                .map(|(_, v)| v)
                .collect::<Vec<_>>()
                .join("_"),
        );
        Ok(())
    }
    fn serialize_value<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), FlattenError> {
        let key = self
            .key
            .take()
            .ok_or_else(|| FlattenError("map value without a key".into()))?;
        self.f.nested(&key, value)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}
