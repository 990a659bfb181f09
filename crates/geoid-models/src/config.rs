//! Reading a component's diffusers `config.json`. Fields the port does not implement are read
//! too, so that a checkpoint asking for them is refused by name instead of running wrong.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{Error, Result};

/// A config value diffusers accepts either once for all blocks or once per block.
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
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

/// Reads and parses `path` as JSON of type `T`, as it stands (for raw `serde_json::Value`s and
/// files that are not model configs; model configs go through [`read_config`]).
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, format!("not a valid config: {e}")))
}

/// Reads the model config `path` as the struct `T`, a `null` field read as the reference runs it
/// (see [`parse_config`]).
pub fn read_config<T: DeserializeOwned>(path: &Path) -> Result<T> {
    parse_config(path, read_json(path)?)
}

/// `value` (the config read from `path`) as the struct `T`. diffusers and transformers pass a
/// `null` field to the model's `__init__` as `None`, and what that does follows Python: an
/// optional field is unset, and a flag is false - even where the flag's default is true
/// (`"flip_sin_to_cos": null` runs without the flip; measured on diffusers 0.43, the UNet output
/// then moves by 0.11). So a top-level `null` is read as `false` wherever the field takes a
/// flag (takes `false` but not a string), and as absent (the field's default) everywhere else; diffusers itself fails on `None`
/// for most numeric fields, so the default there is the lenient reading, not a different answer.
pub fn parse_config<T: DeserializeOwned>(path: &Path, mut value: Value) -> Result<T> {
    let bad = |e: serde_json::Error| Error::format(path, format!("not a valid config: {e}"));
    let nulls: Vec<String> = match value.as_object_mut() {
        Some(map) => {
            let keys: Vec<String> = map
                .iter()
                .filter(|(_, v)| v.is_null())
                .map(|(k, _)| k.clone())
                .collect();
            keys.iter().for_each(|k| {
                map.remove(k);
            });
            keys
        }
        None => Vec::new(),
    };
    T::deserialize(&value).map_err(bad)?;
    for key in nulls {
        let mut with_false = value.clone();
        with_false[key.as_str()] = Value::Bool(false);
        let mut with_text = value.clone();
        with_text[key.as_str()] = Value::String(String::new());
        if T::deserialize(&with_false).is_ok() && T::deserialize(&with_text).is_err() {
            value = with_false;
        }
        tracing::debug!("{}: {key} is null", path.display());
    }
    T::deserialize(value).map_err(bad)
}

/// Refuses a config whose `field` asks for something this port does not implement.
pub fn unsupported(path: &Path, field: &str, value: impl std::fmt::Display) -> Error {
    Error::format(
        path,
        format!("{field} = {value} is not supported by this port (only the Stable Diffusion 2 family is)"),
    )
}
