//! The engine-free `geoid`: it loads no part of libtorch, and hands model commands to
//! `geoid-torch` or, where there is none, says how to get it.

mod common;

use std::process::Command;

use common::ok;

/// The shared objects the dynamic loader maps for `exe` (glibc's ldd mode: the loader lists
/// them and exits before `main`).
fn loaded_objects(exe: &str) -> String {
    let out = Command::new(exe)
        .env("LD_TRACE_LOADED_OBJECTS", "1")
        .output()
        .unwrap();
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn geoid_maps_no_libtorch() {
    let objects = loaded_objects(env!("CARGO_BIN_EXE_geoid"));
    assert!(objects.contains("libc.so"), "{objects}");
    for lib in ["libtorch", "libc10", "libcuda", "libcublas", "libstdc++"] {
        assert!(!objects.contains(lib), "geoid maps {lib}:\n{objects}");
    }
}

#[test]
fn engine_free_commands_are_listed_with_the_model_commands() {
    let h = ok(&["--help"]);
    for c in [
        "consensus",
        "eval",
        "export",
        "synth",
        "scene",
        "predict",
        "guide",
        "run",
    ] {
        assert!(h.contains(&format!("  {c} ")), "help lacks {c}:\n{h}");
    }
}

#[test]
fn without_a_model_binary_model_commands_name_the_fix() {
    // A copy of geoid alone in a folder, with no geoid-torch beside it or on the PATH.
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("geoid");
    std::fs::copy(env!("CARGO_BIN_EXE_geoid"), &exe).unwrap();
    let out = Command::new(&exe)
        .args(["predict", "--images", "x", "--out", "y"])
        .env("PATH", dir.path())
        .env_remove("GEOID_TORCH")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains("no model binary"), "{e}");
    assert!(e.contains("cargo install --path crates/geoid-cli"), "{e}");
    let out = Command::new(&exe)
        .arg("--version")
        .env("PATH", dir.path())
        .output()
        .unwrap();
    let v = String::from_utf8_lossy(&out.stdout);
    assert!(
        v.starts_with("geoid ") && v.contains("engine-free build"),
        "{v}"
    );
}

#[test]
fn a_named_model_binary_that_is_missing_is_an_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_geoid"))
        .args(["guide", "--help"])
        .env("GEOID_TORCH", "/nonexistent/geoid-torch")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("GEOID_TORCH=/nonexistent/geoid-torch: no such file"),
        "{e}"
    );
}

#[cfg(feature = "models")]
#[test]
fn model_commands_reach_geoid_torch() {
    // The model binary's own help (its options), through `geoid`.
    let h = ok(&["predict", "--help"]);
    assert!(
        h.contains("--resolution") && h.contains("--ensemble"),
        "{h}"
    );
    // Its errors too, with its exit code.
    let e = common::err(&[
        "guide",
        "--consensus",
        "/nonexistent.safetensors",
        "--images",
        "/nonexistent-images",
        "--out",
        "/nonexistent-out",
    ]);
    assert!(e.contains("/nonexistent.safetensors"), "{e}");
    // And its version, which names the libtorch.
    let v = ok(&["--version"]);
    assert!(v.contains("libtorch"), "{v}");
}
