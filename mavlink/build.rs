//! Generates the project's MAVLink dialect (`whisker.xml` in this directory and everything it
//! includes) into `OUT_DIR` with `mavlink-bindgen`; `src/lib.rs` includes the result.

use std::env;
use std::fs;
use std::path::{Path, PathBuf};

fn main() {
    let manifest_dir =
        PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    let xml_dir = manifest_dir;
    let out_dir = PathBuf::from(env::var_os("OUT_DIR").expect("OUT_DIR"));

    println!("cargo:rerun-if-changed=build.rs");
    for entry in fs::read_dir(&xml_dir).expect("read the XML directory") {
        let path = entry.expect("mavlink/ entry").path();
        if path.extension().is_some_and(|e| e == "xml") {
            println!("cargo:rerun-if-changed={}", path.display());
        }
    }

    let mut code = Vec::new();
    if let Err(e) = mavlink_bindgen::parser::generate(&xml_dir, Path::new("whisker.xml"), &mut code)
    {
        panic!("mavlink-bindgen failed on mavlink/whisker.xml: {e}");
    }
    let code = String::from_utf8(code).expect("generated code is UTF-8");

    // The generated code gates serde/arbitrary/ts-rs support on Cargo features of the crate
    // that includes it. whiskerd always wants serde (CSV export, JSON) and never the other
    // two, so resolve those gates here instead of declaring look-alike features: `not(any())` is
    // always true (`all()` would trip clippy's non_minimal_cfg), `any()` always false.
    let code = code
        .replace("feature = \"serde\"", "not(any())")
        .replace("feature = \"arbitrary\"", "any()")
        .replace("feature = \"ts-rs\"", "any()")
        // Serde defaults of extension fields name `crate::utils`, which is the mavlink
        // crate's re-export of `mavlink_core`; point it at `mavlink_core` directly.
        .replace(
            "crate::utils::RustDefault",
            "::mavlink_core::utils::RustDefault",
        );

    fs::write(out_dir.join("whisker.rs"), code).expect("write generated dialect");
    fs::write(
        out_dir.join("dialect_mod.rs"),
        "/// The whiskerd dialect, generated from `mavlink/whisker.xml`.\npub mod whisker;\n",
    )
    .expect("write dialect module file");
}
