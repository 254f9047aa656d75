//! Every number of the shipped configuration set, one at a time, to an extreme (±1e308,
//! NaN, 0, a tiny value): the configuration is refused with the key named, or the pipeline
//! built from it runs a synthetic hover without panicking and never flags an estimate OK
//! whose values are not finite. The flight's inputs are generated once from the shipped
//! configuration (the world does not change with the filter's settings).

use toml_edit::{DocumentMut, Item, Value};
use whiskerd::config::{Config, ConfigError};
use whiskerd::estimator::synthetic::Scenario;
use whiskerd::pipeline::synthetic::{fly, reports, run_pipeline, Encoder};
use whiskerd::pipeline::Pipeline;

const SHIPPED: &str = include_str!("../config/hexarotor.toml");

/// Paths to every number in the document (keys; `#i` for an array index).
fn numeric_paths(doc: &DocumentMut) -> Vec<Vec<String>> {
    fn walk_value(v: &Value, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
        match v {
            Value::Float(_) | Value::Integer(_) => out.push(path.clone()),
            Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    path.push(format!("#{i}"));
                    walk_value(x, path, out);
                    path.pop();
                }
            }
            Value::InlineTable(t) => {
                for (k, x) in t.iter() {
                    path.push(k.to_string());
                    walk_value(x, path, out);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    fn walk(item: &Item, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
        match item {
            Item::Value(v) => walk_value(v, path, out),
            Item::Table(t) => {
                for (k, x) in t.iter() {
                    path.push(k.to_string());
                    walk(x, path, out);
                    path.pop();
                }
            }
            Item::ArrayOfTables(a) => {
                for (i, t) in a.iter().enumerate() {
                    path.push(format!("#{i}"));
                    for (k, x) in t.iter() {
                        path.push(k.to_string());
                        walk(x, path, out);
                        path.pop();
                    }
                    path.pop();
                }
            }
            Item::None => {}
        }
    }
    let mut out = Vec::new();
    walk(doc.as_item(), &mut Vec::new(), &mut out);
    out
}

fn index(p: &str) -> usize {
    p.trim_start_matches('#').parse().unwrap()
}

fn set_item(item: &mut Item, path: &[String], v: &Value) -> bool {
    let Some((first, rest)) = path.split_first() else {
        *item = Item::Value(v.clone());
        return true;
    };
    match item {
        Item::Table(t) => t.get_mut(first).is_some_and(|x| set_item(x, rest, v)),
        Item::ArrayOfTables(a) => match (a.get_mut(index(first)), rest.split_first()) {
            (Some(t), Some((k, r))) => t.get_mut(k).is_some_and(|x| set_item(x, r, v)),
            _ => false,
        },
        Item::Value(val) => set_value(val, path, v),
        Item::None => false,
    }
}

fn set_value(val: &mut Value, path: &[String], v: &Value) -> bool {
    let Some((first, rest)) = path.split_first() else {
        *val = v.clone();
        return true;
    };
    match val {
        Value::Array(a) => a
            .get_mut(index(first))
            .is_some_and(|x| set_value(x, rest, v)),
        Value::InlineTable(t) => t.get_mut(first).is_some_and(|x| set_value(x, rest, v)),
        _ => false,
    }
}

/// The document with the number at `path` replaced by `v`; a path whose second element
/// is `#*` (e.g. `rotors.#*.thrust_max`) sets it in every table of that array.
fn set(doc: &DocumentMut, path: &[String], v: Value) -> String {
    let mut d = doc.clone();
    if path.get(1).map(String::as_str) == Some("#*") {
        let mut i = 0;
        loop {
            let mut p = path.to_vec();
            p[1] = format!("#{i}");
            if !set_item(d.as_item_mut(), &p, &v) {
                break;
            }
            i += 1;
        }
        assert!(i > 0, "no number at {path:?}");
    } else {
        assert!(set_item(d.as_item_mut(), path, &v), "no number at {path:?}");
    }
    d.to_string()
}

#[test]
fn extreme_values_are_refused_or_never_flagged_ok() {
    let cfg = Config::from_toml_str(SHIPPED, "hexarotor.toml").unwrap();
    let enc = Encoder::new(&cfg, &[]);
    let sc = Scenario {
        wind_w: nalgebra::Vector3::new(2.0, -1.0, 0.0),
        ..Scenario::default()
    };
    let flight = fly(&cfg, sc, 21, 1.5, &enc);
    let doc: DocumentMut = SHIPPED.parse().unwrap();
    let mut paths = numeric_paths(&doc);
    assert!(paths.len() > 100, "{} numbers", paths.len());
    // Every rotor's (every whisker's) value at once, as a wrong unit or a copy-paste would.
    let mut all: Vec<Vec<String>> = paths
        .iter()
        .filter(|p| p.get(1).is_some_and(|s| s == "#0"))
        .map(|p| {
            let mut q = p.clone();
            q[1] = "#*".into();
            q
        })
        .collect();
    paths.append(&mut all);
    let (mut refused, mut accepted, mut ok_estimates) = (0, 0, 0);
    for path in &paths {
        for v in [
            Value::from(1e308),
            Value::from(-1e308),
            Value::from(f64::NAN),
            Value::from(0.0),
            Value::from(1e-300),
        ] {
            let text = set(&doc, path, v.clone());
            let name = path.join(".");
            match Config::from_toml_str(&text, "mutated.toml") {
                Err(ConfigError::Invalid { key, .. }) => {
                    assert!(!key.is_empty(), "{name} = {v}: no key named");
                    refused += 1;
                }
                Err(_) => refused += 1,
                // Loads, but the filter refuses it at start (a clear error, as the daemon
                // gives it).
                Ok(c) if Pipeline::new(&c, &[]).is_err() => refused += 1,
                Ok(c) => {
                    accepted += 1;
                    let (out, _) = run_pipeline(&c, &flight.inputs, |_| 1_000);
                    for r in reports(&out).iter().filter(|r| r.is_ok()) {
                        let e = &r.estimate;
                        let finite = [e.v_wind_w, e.f_touch_w, e.f_drag_w, e.v_air_b]
                            .iter()
                            .all(|x| x.mean.iter().chain(x.cov.iter()).all(|y| y.is_finite()));
                        assert!(finite, "{name} = {v}: a non-finite estimate flagged OK");
                        ok_estimates += 1;
                    }
                }
            }
        }
    }
    eprintln!(
        "{} numbers x 5 values: {refused} refused, {accepted} accepted ({ok_estimates} OK estimates, all finite)",
        paths.len()
    );
    assert!(accepted > 0 && refused > 0);
}
