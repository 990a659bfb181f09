//! Finds libtorch the way torch-sys does (LIBTORCH, LIBTORCH_USE_PYTORCH with the active
//! Python, or /usr/lib/libtorch.so) and stops with the project's install command when it is
//! not there or not version 2.11.

use std::process::Command;

const WANT: &str = "2.11";
const FIX: &str = "run `eval \"$(bash scripts/torch-env.sh)\"` in the repository (it installs the PyPI \
package torch==2.11.0 into ~/.cache/geoid/torch-2.11.0 when missing and sets LIBTORCH_USE_PYTORCH, \
VIRTUAL_ENV and PATH), then build again; or use `bash scripts/test.sh` / `bash scripts/main-job.sh`, \
which do it themselves";

fn fail(what: &str) -> ! {
    eprintln!("\nlibtorch {WANT}.0 is needed to build geoid's models: {what}.\nFix: {FIX}.\n");
    std::process::exit(1);
}

fn main() {
    for v in [
        "LIBTORCH",
        "LIBTORCH_USE_PYTORCH",
        "VIRTUAL_ENV",
        "LIBTORCH_BYPASS_VERSION_CHECK",
    ] {
        println!("cargo:rerun-if-env-changed={v}");
    }
    if let Ok(dir) = std::env::var("LIBTORCH") {
        if !std::path::Path::new(&dir).join("lib").is_dir() {
            fail(&format!("LIBTORCH={dir} has no lib folder"));
        }
        return;
    }
    if std::env::var_os("LIBTORCH_USE_PYTORCH").is_some() {
        let python = if std::env::var_os("VIRTUAL_ENV").is_some() {
            "python"
        } else {
            "python3"
        };
        let out = Command::new(python)
            .args(["-c", "import torch; print(torch.__version__)"])
            .output();
        let version = match out {
            Ok(o) if o.status.success() => String::from_utf8_lossy(&o.stdout).trim().to_string(),
            Ok(_) => fail(&format!(
                "LIBTORCH_USE_PYTORCH is set but `{python}` cannot import torch"
            )),
            Err(e) => fail(&format!(
                "LIBTORCH_USE_PYTORCH is set but `{python}` does not run ({e})"
            )),
        };
        let bypass = std::env::var_os("LIBTORCH_BYPASS_VERSION_CHECK").is_some();
        if !bypass && !version.starts_with(&format!("{WANT}.")) {
            fail(&format!(
                "`{python}` has torch {version}, tch 0.24 binds {WANT}.0"
            ));
        }
        return;
    }
    if std::path::Path::new("/usr/lib/libtorch.so").exists() {
        return;
    }
    fail("neither LIBTORCH nor LIBTORCH_USE_PYTORCH is set and there is no /usr/lib/libtorch.so");
}
