//! Reading a component's diffusers `config.json`. Fields the port does not implement are read
//! too, so that a checkpoint asking for them is refused by name instead of running wrong.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Deserialize;

use crate::error::{Error, Result};

/// A config value diffusers accepts either once for all blocks or once per block.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum PerBlock<T> {
    /// The same value for every block.
    All(T),
    /// One value per block, in block order.
    Each(Vec<T>),
}

impl<T: Clone> PerBlock<T> {
    /// The value for block `i` of `n`; a list of the wrong length is an error naming `field`.
    pub fn get(&self, i: usize, n: usize, field: &str) -> Result<T> {
        match self {
            PerBlock::All(v) => Ok(v.clone()),
            PerBlock::Each(v) if v.len() == n => Ok(v[i].clone()),
            PerBlock::Each(v) => Err(Error::Input(format!(
                "config field {field} has {} entries for {n} blocks",
                v.len()
            ))),
        }
    }

    /// The last block's value (the mid block takes it).
    pub fn last(&self, n: usize, field: &str) -> Result<T> {
        self.get(n.saturating_sub(1), n, field)
    }
}

/// Reads and parses `path` as the config struct `T`.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, format!("not a valid config: {e}")))
}

/// Refuses a config whose `field` asks for something this port does not implement.
pub fn unsupported(path: &Path, field: &str, value: impl std::fmt::Display) -> Error {
    Error::format(
        path,
        format!("{field} = {value} is not supported by this port (only the Stable Diffusion 2 family is)"),
    )
}
