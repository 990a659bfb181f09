//! How the engine-free `geoid` hands a model command to `geoid-torch`, and how either binary
//! finds the other.
//!
//! `geoid` replaces itself by `geoid-torch` with the very same arguments (`exec` on Unix), so
//! the model binary's exit code, signals, standard streams and terminal are the user's, and its
//! own parser gives the help and the errors of the model commands.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

/// The file name of the model binary.
pub const TORCH_BIN: &str = "geoid-torch";
/// Names the model binary explicitly (a path), before the one beside `geoid` and the PATH.
pub const TORCH_ENV: &str = "GEOID_TORCH";
/// The file name of the engine-free binary.
pub const ENGINE_FREE_BIN: &str = "geoid";

/// Arguments of a model command as the engine-free binary sees them: everything, unparsed,
/// so `geoid predict --help` shows the model binary's own help.
#[derive(clap::Args, Debug)]
#[command(disable_help_flag = true)]
pub struct Forwarded {
    /// What follows the command's name (the model binary parses it).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
    pub args: Vec<OsString>,
}

/// The model binary: `$GEOID_TORCH`, else `geoid-torch` beside this executable, else on the
/// PATH.
pub fn torch_exe() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os(TORCH_ENV) {
        let p = PathBuf::from(p);
        if !p.is_file() {
            bail!(
                "{TORCH_ENV}={}: no such file; point it at a geoid-torch binary or unset it",
                p.display()
            );
        }
        return Ok(p);
    }
    if let Some(p) = beside_this_exe(TORCH_BIN) {
        return Ok(p);
    }
    if let Some(p) = on_path(TORCH_BIN) {
        return Ok(p);
    }
    bail!(
        "this command runs a model, and this install of geoid has no model binary ({TORCH_BIN} \
         was not found beside {} nor on the PATH, and {TORCH_ENV} is not set). The engine-free \
         build (`--no-default-features`) has consensus, eval, export, synth, scene and the \
         consensus benchmarks only. Fix: install the full build, which needs libtorch 2.11: \
         `eval \"$(bash scripts/torch-env.sh)\" && cargo install --path crates/geoid-cli`",
        std::env::current_exe()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|_| ENGINE_FREE_BIN.into())
    )
}

/// The engine-free binary for spawning engine-free commands from either binary (the
/// consensus benchmark times `geoid consensus` processes as a user runs them): `geoid` beside
/// this executable, else this executable itself.
pub fn engine_free_exe() -> Result<PathBuf> {
    if let Some(p) = beside_this_exe(ENGINE_FREE_BIN) {
        return Ok(p);
    }
    std::env::current_exe().context("locating the geoid binary")
}

fn beside_this_exe(name: &str) -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let p = exe.parent()?.join(name);
    p.is_file().then_some(p)
}

fn on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// Runs the model binary on `args` (the command line without the program's name) and does
/// not come back unless it cannot be started.
pub fn exec_torch(args: &[OsString]) -> Result<std::convert::Infallible> {
    exec(&torch_exe()?, args)
}

#[cfg(unix)]
fn exec(exe: &Path, args: &[OsString]) -> Result<std::convert::Infallible> {
    use std::os::unix::process::CommandExt;
    let err = std::process::Command::new(exe).args(args).exec();
    Err(err).with_context(|| format!("starting {}", exe.display()))
}

#[cfg(not(unix))]
fn exec(exe: &Path, args: &[OsString]) -> Result<std::convert::Infallible> {
    let status = std::process::Command::new(exe)
        .args(args)
        .status()
        .with_context(|| format!("starting {}", exe.display()))?;
    std::process::exit(status.code().unwrap_or(1));
}
