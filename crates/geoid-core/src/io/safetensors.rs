//! Reading and writing the safetensors format tensor by tensor.
//!
//! The format is an 8-byte little-endian header length, a JSON header (`name -> {dtype, shape,
//! data_offsets}` plus `__metadata__` of strings) and the raw little-endian data. The reader maps
//! the file and lets the `safetensors` crate parse and validate the header; each tensor is then
//! either lent straight from the map ([`SafetensorsFile::read_floats`]: f32 data at an aligned
//! offset, which is what this module's writer and the reference one lay out) or copied out of
//! it on its own, so peak memory is the size of the tensors a command needs rather than twice
//! the file, which matters at 128 views (a 600 MB geometry file), and a read of a geometry or
//! predictions file costs page mappings instead of a copy of every byte.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use memmap2::{Mmap, MmapOptions};
use safetensors::tensor::TensorInfo as HeaderEntry;
use safetensors::SafeTensors;
use serde_json::{Map as JsonMap, Value};

use crate::buffer::{Floats, Lender};
use crate::error::{Error, Result};
use crate::io::atomic::{write_atomic_with, Durability};

/// Largest header accepted, as the reference implementation does (100 MB).
const MAX_HEADER: u64 = 100_000_000;

/// One tensor's entry in the header.
#[derive(Clone, Debug)]
pub struct TensorInfo {
    /// Safetensors dtype name (`F32`, `F16`, `BF16`, `F64`, `I32`, `I64`, `U8`, `BOOL`, ...).
    pub dtype: String,
    /// Dimensions.
    pub shape: Vec<usize>,
    begin: usize,
    end: usize,
}

/// An open safetensors file whose header has been read.
///
/// The file is memory-mapped. Like every input of geoid it is taken to be read-only while it
/// is open: a file that another process truncates under the map makes a later read fault
/// (SIGBUS) instead of failing with an error, which is the price of not copying it.
pub struct SafetensorsFile {
    path: PathBuf,
    /// Kept open for the maps of lent tensors.
    file: File,
    map: Mmap,
    data_start: usize,
    tensors: BTreeMap<String, TensorInfo>,
    metadata: BTreeMap<String, String>,
}

/// The element size of the dtypes this module converts; the crate knows more (F8, F4, C64,
/// ...), which nothing here can use, so files holding them are refused when opened.
fn dtype_size(dtype: &str) -> Option<usize> {
    Some(match dtype {
        "F64" | "I64" | "U64" => 8,
        "F32" | "I32" | "U32" => 4,
        "F16" | "BF16" | "I16" | "U16" => 2,
        "U8" | "I8" | "BOOL" => 1,
        _ => return None,
    })
}

/// The format lays the tensors end to end over the whole data buffer: no overlap (two names
/// for one byte range would alias) and no holes (bytes no tensor owns could carry anything).
fn check_packed(path: &Path, spans: &mut [(usize, usize, &str)], data_len: usize) -> Result<()> {
    spans.sort_unstable();
    let mut at = 0;
    for &(begin, end, name) in spans.iter() {
        if begin != at {
            let what = if begin < at {
                "overlaps the tensor before it"
            } else {
                "leaves a hole before it"
            };
            return Err(Error::format(
                path,
                format!(
                    "tensor `{name}`: data_offsets [{begin}, {end}] {what} (the format lays tensors end to end); the file is corrupt or was not written as safetensors"
                ),
            ));
        }
        at = end;
    }
    if at != data_len {
        return Err(Error::format(
            path,
            format!("{} bytes after the last tensor's data: the file is corrupt or was not written as safetensors", data_len - at),
        ));
    }
    Ok(())
}

/// Says, tensor by tensor, why the crate refused a header: its own errors name no tensor (or
/// no offsets), and the messages here are what users and the hostile-input tests read.
fn explain(
    path: &Path,
    header: &[u8],
    data_len: usize,
    err: &safetensors::SafeTensorError,
) -> Error {
    let json: JsonMap<String, Value> = match serde_json::from_slice(header) {
        Ok(json) => json,
        Err(e) => return Error::format(path, format!("safetensors header is not JSON: {e}")),
    };
    let mut spans = Vec::new();
    for (name, entry) in &json {
        if name == "__metadata__" {
            continue;
        }
        let bad = |what: &str| Error::format(path, format!("tensor `{name}`: {what}"));
        if let Some(dtype) = entry.get("dtype").and_then(Value::as_str) {
            if dtype_size(dtype).is_none() {
                return bad(&format!("unsupported dtype {dtype}"));
            }
        }
        let info: HeaderEntry = match serde_json::from_value(entry.clone()) {
            Ok(info) => info,
            Err(e) => return bad(&e.to_string()),
        };
        let (begin, end) = info.data_offsets;
        if end < begin || end > data_len || Some(end - begin) != byte_len(&info) {
            return bad("data_offsets do not match its shape or lie outside the file");
        }
        spans.push((begin, end, name.as_str()));
    }
    if let Err(e) = check_packed(path, &mut spans, data_len) {
        return e;
    }
    Error::format(path, format!("not a readable safetensors header: {err}"))
}

/// The bytes a header entry's shape needs; `None` when that overflows. Checked: a corrupt
/// header must not overflow into a size that happens to match.
fn byte_len(info: &HeaderEntry) -> Option<usize> {
    let size = dtype_size(&info.dtype.to_string())?;
    info.shape
        .iter()
        .try_fold(size, |acc, &d| acc.checked_mul(d))
}

impl SafetensorsFile {
    /// Opens `path` and parses its header.
    pub fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        // SAFETY: the map is only read, and geoid's inputs are not modified while a command
        // runs (see the type's doc); a concurrent truncation faults rather than corrupting.
        let map = unsafe { Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
        let Some(len_bytes) = map.first_chunk::<8>() else {
            return Err(Error::format(
                path,
                "not a safetensors file: shorter than its 8-byte header length",
            ));
        };
        let header_len = u64::from_le_bytes(*len_bytes);
        if header_len > MAX_HEADER || 8 + header_len > map.len() as u64 {
            return Err(Error::format(
                path,
                "not a safetensors file: the header length does not fit the file",
            ));
        }
        let data_start = 8 + header_len as usize;
        let data_len = map.len() - data_start;
        let (_, header) = SafeTensors::read_metadata(&map)
            .map_err(|e| explain(path, &map[8..data_start], data_len, &e))?;
        let mut tensors = BTreeMap::new();
        for (name, info) in header.tensors() {
            let bad = |what: &str| Error::format(path, format!("tensor `{name}`: {what}"));
            let dtype = info.dtype.to_string();
            if dtype_size(&dtype).is_none() {
                return Err(bad(&format!("unsupported dtype {dtype}")));
            }
            // The crate accepts any dimensions beside a zero; absurd ones would still ask
            // the caller for absurd buffers. An empty tensor of sane sizes (no views) is the
            // caller's to judge.
            let empty = info.data_offsets.0 == info.data_offsets.1;
            if empty && info.shape.iter().any(|&d| d as u64 > 1 << 32) {
                return Err(bad("shape is larger than the file could hold"));
            }
            let (begin, end) = info.data_offsets;
            let shape = info.shape.clone();
            tensors.insert(
                name,
                TensorInfo {
                    dtype,
                    shape,
                    begin,
                    end,
                },
            );
        }
        let metadata = header
            .metadata()
            .clone()
            .unwrap_or_default()
            .into_iter()
            .collect();
        Ok(SafetensorsFile {
            path: path.to_path_buf(),
            file,
            map,
            data_start,
            tensors,
            metadata,
        })
    }

    /// The file this was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The header entry of a tensor, if present.
    pub fn info(&self, name: &str) -> Option<&TensorInfo> {
        self.tensors.get(name)
    }

    /// The names of all tensors, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(|s| s.as_str())
    }

    /// A `__metadata__` entry.
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(|s| s.as_str())
    }

    /// A tensor's bytes in the map, with its header entry.
    fn raw(&self, name: &str) -> Result<(&TensorInfo, &[u8])> {
        let info = self
            .tensors
            .get(name)
            .ok_or_else(|| Error::format(&self.path, format!("has no tensor `{name}`")))?;
        let bytes = &self.map[self.data_start + info.begin..self.data_start + info.end];
        Ok((info, bytes))
    }

    /// A tensor converted to f32 (from F32, F16, BF16 or F64), with its shape.
    ///
    /// `&mut self` although the map is only read: callers hold the file mutably, and the
    /// signature stays the one they were written against.
    pub fn read_f32(&mut self, name: &str) -> Result<(Vec<usize>, Vec<f32>)> {
        let (info, bytes) = self.raw(name)?;
        Ok((
            info.shape.clone(),
            self.convert_f32(name, &info.dtype, bytes)?,
        ))
    }

    /// A float tensor as [`Floats`], with its shape: lent from a map of its own bytes without a
    /// copy when it is f32 at a 4-aligned offset on a little-endian machine, else converted into
    /// a buffer of its own. A map per tensor, so that the memory of each is given back when its
    /// values are dropped (the geometry's points go after the confidence filter while its depth
    /// maps stay to the end: one map of the whole file kept every page of it that was read).
    pub fn read_floats(&mut self, name: &str) -> Result<(Vec<usize>, Floats)> {
        let (info, bytes) = self.raw(name)?;
        let shape = info.shape.clone();
        let offset = self.data_start + info.begin;
        let lendable = info.dtype == "F32"
            && !bytes.is_empty()
            && offset.is_multiple_of(std::mem::align_of::<f32>())
            && cfg!(target_endian = "little");
        if lendable {
            // SAFETY: as the file's own map (see `open`): only read, and inputs are not
            // modified while a command runs.
            let map = unsafe {
                MmapOptions::new()
                    .offset(offset as u64)
                    .len(bytes.len())
                    .map(&self.file)
            }
            .map_err(|e| Error::io(&self.path, e))?;
            return Ok((shape, Floats::lent(Arc::new(Mapped(map)))));
        }
        let data = self.convert_f32(name, &info.dtype, bytes)?;
        Ok((shape, data.into()))
    }

    /// A float tensor split along its first dimension (lent or converted as
    /// [`read_floats`](Self::read_floats) does; parts of one lent tensor share its map), with
    /// the shape.
    pub fn read_f32_split(&mut self, name: &str) -> Result<(Vec<usize>, Vec<Floats>)> {
        let (shape, all) = self.read_floats(name)?;
        let first = shape.first().copied().unwrap_or(0);
        if first == 0 {
            return Ok((shape, Vec::new()));
        }
        let per = all.len() / first;
        let all = all.into_shared();
        let parts = (0..first)
            .map(|i| all.part(i * per..(i + 1) * per))
            .collect();
        Ok((shape, parts))
    }

    fn convert_f32(&self, name: &str, dtype: &str, buf: &[u8]) -> Result<Vec<f32>> {
        Ok(match dtype {
            "F32" => {
                // The map is not aligned for f32 in general: copy bytes, then fix their order.
                let mut data = vec![0f32; buf.len() / 4];
                bytemuck::cast_slice_mut(&mut data).copy_from_slice(buf);
                fix_endianness(&mut data);
                data
            }
            "F64" => buf
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32)
                .collect(),
            "F16" => buf
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            "BF16" => buf
                .chunks_exact(2)
                .map(|c| f32::from_bits((u16::from_le_bytes([c[0], c[1]]) as u32) << 16))
                .collect(),
            other => {
                return Err(Error::format(
                    &self.path,
                    format!("tensor `{name}` is {other}, expected a float type"),
                ))
            }
        })
    }

    /// A tensor converted to i64 (from I32, I64, U8, U16, U32 or BOOL), with its shape.
    pub fn read_i64(&mut self, name: &str) -> Result<(Vec<usize>, Vec<i64>)> {
        let (info, buf) = self.raw(name)?;
        let data = match info.dtype.as_str() {
            "I32" => buf
                .chunks_exact(4)
                .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64)
                .collect(),
            "U32" => buf
                .chunks_exact(4)
                .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64)
                .collect(),
            "I64" => buf
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect(),
            "U16" => buf
                .chunks_exact(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]) as i64)
                .collect(),
            "U8" | "BOOL" => buf.iter().map(|&b| b as i64).collect(),
            other => {
                return Err(Error::format(
                    &self.path,
                    format!("tensor `{name}` is {other}, expected an integer type"),
                ))
            }
        };
        Ok((info.shape.clone(), data))
    }

    /// [`read_floats`](Self::read_floats) of a tensor whose shape must equal `expected`.
    pub fn read_floats_shaped(
        &mut self,
        name: &str,
        expected: &[Option<usize>],
    ) -> Result<(Vec<usize>, Floats)> {
        let (shape, data) = self.read_floats(name)?;
        check_shape(&self.path, name, &shape, expected)?;
        Ok((shape, data))
    }

    /// A float tensor whose shape must equal `expected` (`None` = any size in that place).
    pub fn read_f32_shaped(
        &mut self,
        name: &str,
        expected: &[Option<usize>],
    ) -> Result<(Vec<usize>, Vec<f32>)> {
        let (shape, data) = self.read_f32(name)?;
        check_shape(&self.path, name, &shape, expected)?;
        Ok((shape, data))
    }
}

/// Safetensors data is little-endian; on a big-endian machine the bytes read straight into
/// f32 buffers are swapped into place.
fn fix_endianness(data: &mut [f32]) {
    if cfg!(target_endian = "big") {
        for v in data.iter_mut() {
            *v = f32::from_bits(v.to_bits().swap_bytes());
        }
    }
}

/// A map of f32 values (at a 4-aligned address: the map starts at a page boundary plus the
/// file offset's remainder), lent to [`Floats`].
struct Mapped(Mmap);

// SAFETY: the map is never written through and lives as long as this (it is held here), so the
// slice is the same on every call; that nothing else writes the file while it is mapped is the
// reader's standing condition on every input (see `SafetensorsFile`).
unsafe impl Lender for Mapped {
    fn values(&self) -> &[f32] {
        bytemuck::cast_slice(&self.0)
    }
}

/// Checks `shape` against a pattern, with a message that shows both.
pub fn check_shape(
    path: &Path,
    name: &str,
    shape: &[usize],
    expected: &[Option<usize>],
) -> Result<()> {
    let ok = shape.len() == expected.len()
        && shape
            .iter()
            .zip(expected)
            .all(|(s, e)| e.is_none_or(|e| e == *s));
    if ok {
        return Ok(());
    }
    let want: Vec<String> = expected
        .iter()
        .map(|e| e.map_or("*".to_string(), |v| v.to_string()))
        .collect();
    Err(Error::format(
        path,
        format!(
            "tensor `{name}` has shape {shape:?}, expected [{}]",
            want.join(", ")
        ),
    ))
}

/// Data of one tensor to write, borrowed from the caller.
pub enum TensorData<'a> {
    /// Little-endian f32.
    F32(&'a [f32]),
    /// Little-endian i32.
    I32(&'a [i32]),
    /// Little-endian u32.
    U32(&'a [u32]),
    /// Bytes.
    U8(&'a [u8]),
    /// f32 data in several slices, written one after another.
    F32Parts(Vec<&'a [f32]>),
    /// u32 data in several slices, written one after another.
    U32Parts(Vec<&'a [u32]>),
    /// f32 data in several slices, written as u16: every value must be an integer in u16
    /// range (the caller has checked). Narrowed a block at a time as it is written, so that
    /// no u16 copy of the whole tensor is made: at 128 views the consensus file's pixel and
    /// count tensors would be 385 MB of fresh memory, which costs more than the conversion.
    F32AsU16Parts(Vec<&'a [f32]>),
    /// u32 data in several slices, written as u16: every value must fit (the caller has
    /// checked). Narrowed as it is written, like [`TensorData::F32AsU16Parts`].
    U32AsU16Parts(Vec<&'a [u32]>),
}

impl TensorData<'_> {
    fn dtype(&self) -> &'static str {
        match self {
            TensorData::F32(_) => "F32",
            TensorData::I32(_) => "I32",
            TensorData::U32(_) => "U32",
            TensorData::U8(_) => "U8",
            TensorData::F32Parts(_) => "F32",
            TensorData::U32Parts(_) => "U32",
            TensorData::F32AsU16Parts(_) | TensorData::U32AsU16Parts(_) => "U16",
        }
    }

    fn byte_len(&self) -> usize {
        match self {
            TensorData::F32(d) => d.len() * 4,
            TensorData::I32(d) => d.len() * 4,
            TensorData::U32(d) => d.len() * 4,
            TensorData::U8(d) => d.len(),
            TensorData::F32Parts(p) => p.iter().map(|d| d.len()).sum::<usize>() * 4,
            TensorData::U32Parts(p) => p.iter().map(|d| d.len()).sum::<usize>() * 4,
            TensorData::F32AsU16Parts(p) => p.iter().map(|d| d.len()).sum::<usize>() * 2,
            TensorData::U32AsU16Parts(p) => p.iter().map(|d| d.len()).sum::<usize>() * 2,
        }
    }

    /// Writes bytes `range` of the tensor's little-endian data, converting only the values that
    /// the range touches.
    fn write_range<W: Write>(&self, w: &mut W, range: Range<usize>) -> std::io::Result<()> {
        match self {
            TensorData::F32(d) => write_words_range(w, &[bytemuck::cast_slice(d)], range),
            TensorData::I32(d) => write_words_range(w, &[bytemuck::cast_slice(d)], range),
            TensorData::U32(d) => write_words_range(w, &[d], range),
            TensorData::U8(d) => w.write_all(&d[range]),
            TensorData::F32Parts(parts) => {
                let words: Vec<&[u32]> = parts.iter().map(|p| bytemuck::cast_slice(p)).collect();
                write_words_range(w, &words, range)
            }
            TensorData::U32Parts(parts) => write_words_range(w, parts, range),
            // `as u16` is exact on what the callers checked; it would saturate on anything else.
            TensorData::F32AsU16Parts(parts) => write_narrowed_range(w, parts, range, |x| x as u16),
            TensorData::U32AsU16Parts(parts) => write_narrowed_range(w, parts, range, |x| x as u16),
        }
    }
}

/// Bytes `range` of the 4-byte words of `parts`, one after another.
fn write_words_range<W: Write>(
    w: &mut W,
    parts: &[&[u32]],
    range: Range<usize>,
) -> std::io::Result<()> {
    let (sub, mut w) = values_in(w, parts, range, 4);
    sub.iter().try_for_each(|d| write_words(&mut w, d))
}

/// Bytes `range` of the values of `parts` narrowed to u16 by `to_u16`, one after another.
fn write_narrowed_range<W: Write, T: Copy>(
    w: &mut W,
    parts: &[&[T]],
    range: Range<usize>,
    to_u16: impl Fn(T) -> u16,
) -> std::io::Result<()> {
    let (sub, mut w) = values_in(w, parts, range, 2);
    write_narrowed(&mut w, &sub, to_u16)
}

/// The values of `parts` that bytes `range` of their `size`-byte encodings touch, and a writer
/// that passes on exactly those bytes of the values' encodings written to it.
fn values_in<'p, 'w, T, W>(
    w: &'w mut W,
    parts: &[&'p [T]],
    range: Range<usize>,
    size: usize,
) -> (Vec<&'p [T]>, Trim<'w, W>) {
    let sub = sub_parts(parts, range.start / size, range.end.div_ceil(size));
    let trim = Trim {
        inner: w,
        skip: range.start % size,
        left: range.len(),
    };
    (sub, trim)
}

/// Values `lo..hi` of `parts` taken one after another, as sub-slices of the parts.
fn sub_parts<'p, T>(parts: &[&'p [T]], lo: usize, hi: usize) -> Vec<&'p [T]> {
    let mut out = Vec::new();
    let mut start = 0;
    for part in parts {
        let end = start + part.len();
        let (a, b) = (lo.max(start), hi.min(end));
        if a < b {
            out.push(&part[a - start..b - start]);
        }
        start = end;
    }
    out
}

/// Passes on the bytes written to it after the first `skip`, and at most `left` of them.
struct Trim<'w, W> {
    inner: &'w mut W,
    skip: usize,
    left: usize,
}

impl<W: Write> Write for Trim<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let drop = self.skip.min(buf.len());
        self.skip -= drop;
        let keep = (buf.len() - drop).min(self.left);
        self.inner.write_all(&buf[drop..drop + keep])?;
        self.left -= keep;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Writes the values of `parts` one after another as little-endian u16, narrowed by `to_u16`
/// through a buffer of 64 KiB.
fn write_narrowed<W: Write, T: Copy>(
    w: &mut W,
    parts: &[&[T]],
    to_u16: impl Fn(T) -> u16,
) -> std::io::Result<()> {
    const BLOCK: usize = 32_768;
    let values = parts.iter().map(|p| p.len()).sum::<usize>();
    let mut buf: Vec<u8> = Vec::with_capacity(2 * BLOCK.min(values));
    for part in parts {
        for block in part.chunks(BLOCK) {
            buf.clear();
            buf.extend(block.iter().flat_map(|&x| to_u16(x).to_le_bytes()));
            w.write_all(&buf)?;
        }
    }
    Ok(())
}

/// Writes 4-byte words little-endian: straight from memory on a little-endian machine, byte
/// swapped in chunks elsewhere.
fn write_words<W: Write>(w: &mut W, words: &[u32]) -> std::io::Result<()> {
    if cfg!(target_endian = "little") {
        return w.write_all(bytemuck::cast_slice(words));
    }
    for c in words.chunks(16_384) {
        let bytes: Vec<u8> = c.iter().flat_map(|v| v.to_le_bytes()).collect();
        w.write_all(&bytes)?;
    }
    Ok(())
}

/// Collects tensors and metadata, then writes one safetensors file atomically.
///
/// Not the crate's `serialize_to_file`: that wants each tensor as one contiguous slice, so the
/// consensus file's tensors gathered from per-view parts would each be copied first (254 MB
/// for the largest at 128 views), and it writes a private (0600) temp file without a flush,
/// where [`write_atomic_with`] gives shared permissions, [`Durability`] and the cleanup of a
/// killed writer's temp file. At 128 views the peak memory of `geoid consensus` came out the
/// same either way (2.49 GB against 2.50 GB, median of 3): the peak is the consensus itself.
#[derive(Default)]
pub struct SafetensorsWriter<'a> {
    tensors: Vec<(String, Vec<usize>, TensorData<'a>)>,
    metadata: BTreeMap<String, String>,
    durability: Durability,
    direct: bool,
}

impl<'a> SafetensorsWriter<'a> {
    /// An empty writer.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a tensor; its element count must equal the product of `shape`.
    pub fn add(&mut self, name: &str, shape: &[usize], data: TensorData<'a>) {
        let count: usize = shape.iter().product();
        let size = dtype_size(data.dtype()).expect("known dtype");
        assert_eq!(
            count * size,
            data.byte_len(),
            "tensor `{name}`: data does not match shape {shape:?}"
        );
        self.tensors.push((name.to_string(), shape.to_vec(), data));
    }

    /// Sets a `__metadata__` entry.
    pub fn metadata(&mut self, key: &str, value: String) {
        self.metadata.insert(key.to_string(), value);
    }

    /// How durable the write is to be ([`Durability::Synced`] unless set).
    pub fn durability(&mut self, d: Durability) {
        self.durability = d;
    }

    /// Writes around the page cache where the filesystem allows (see `io::direct`): for a
    /// large file that no one reads right after.
    pub fn direct_io(&mut self) {
        self.direct = true;
    }

    /// Writes the file atomically. Tensors are laid out in name order, as the reference does.
    pub fn write(mut self, path: &Path) -> Result<()> {
        self.tensors.sort_by(|a, b| a.0.cmp(&b.0));
        let mut header = JsonMap::new();
        if !self.metadata.is_empty() {
            let m: JsonMap<String, Value> = self
                .metadata
                .iter()
                .map(|(k, v)| (k.clone(), Value::String(v.clone())))
                .collect();
            header.insert("__metadata__".into(), Value::Object(m));
        }
        let mut offset = 0usize;
        for (name, shape, data) in &self.tensors {
            let len = data.byte_len();
            header.insert(
                name.clone(),
                serde_json::json!({
                    "dtype": data.dtype(),
                    "shape": shape,
                    "data_offsets": [offset, offset + len],
                }),
            );
            offset += len;
        }
        let mut header = serde_json::to_vec(&Value::Object(header)).expect("JSON of strings");
        while !header.len().is_multiple_of(8) {
            header.push(b' ');
        }
        let tensors = &self.tensors;
        let try_direct = self.direct;
        write_atomic_with(path, self.durability, |w| {
            let mut head = (header.len() as u64).to_le_bytes().to_vec();
            head.extend_from_slice(&header);
            #[cfg(unix)]
            {
                let mut at = head.len();
                let placed: Vec<(Range<usize>, &TensorData)> = tensors
                    .iter()
                    .map(|(_, _, data)| {
                        let start = at;
                        at += data.byte_len();
                        (start..at, data)
                    })
                    .collect();
                let file: &File = w.get_ref();
                if try_direct {
                    let fill = |offset: u64, buf: &mut [u8]| {
                        fill_segment(&head, &placed, offset as usize, buf)
                    };
                    let segment = crate::io::direct::SEGMENT;
                    if crate::io::direct::write_file(file, at as u64, segment, fill)? {
                        return Ok(());
                    }
                }
                // Through the page cache: the tensors in parallel, each at its place, straight
                // from their memory (copying 150 MB into the page cache, the consensus file at
                // 16 views, is most of such a write, and one core copies at about half the
                // speed two do).
                use rayon::prelude::*;
                use std::os::unix::fs::FileExt;
                file.write_all_at(&head, 0)?;
                placed.par_iter().try_for_each(|(r, data)| {
                    let mut out = At {
                        file,
                        at: r.start as u64,
                    };
                    data.write_range(&mut out, 0..data.byte_len())
                })
            }
            #[cfg(not(unix))]
            {
                let _ = try_direct;
                w.write_all(&head)?;
                for (_, _, data) in tensors {
                    data.write_range(w, 0..data.byte_len())?;
                }
                Ok(())
            }
        })
    }
}

/// Writes into a file at an offset that advances with each write (positional writes, which
/// threads writing different ranges of one file can issue at once).
#[cfg(unix)]
struct At<'f> {
    file: &'f File,
    at: u64,
}

#[cfg(unix)]
impl Write for At<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        use std::os::unix::fs::FileExt;
        let n = self.file.write_at(buf, self.at)?;
        self.at += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Bytes `offset..offset + buf.len()` of a file that is `head` followed by the tensors at their
/// places (in order, back to back).
#[cfg(unix)]
fn fill_segment(
    head: &[u8],
    placed: &[(Range<usize>, &TensorData)],
    offset: usize,
    buf: &mut [u8],
) -> std::io::Result<()> {
    let end = offset + buf.len();
    let mut out: &mut [u8] = buf;
    if offset < head.len() {
        out.write_all(&head[offset..head.len().min(end)])?;
    }
    let first = placed.partition_point(|(r, _)| r.end <= offset);
    for (r, data) in placed[first..].iter().take_while(|(r, _)| r.start < end) {
        let (a, b) = (r.start.max(offset), r.end.min(end));
        data.write_range(&mut out, a - r.start..b - r.start)?;
    }
    match out.is_empty() {
        true => Ok(()),
        false => Err(std::io::Error::other(
            "a segment of the file was not filled (the tensors' sizes disagree)",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_metadata_and_dtypes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.safetensors");
        let a = [1.5f32, -2.0, 3.25, 0.0, 7.0, 8.0];
        let b = [1i32, -5];
        let c = [0u8, 1, 1];
        let (d0, d1) = ([0f32, 65535.0], [7f32, 2.0, 9.0]);
        let e: Vec<u32> = (0..70_000).map(|i| i % 65_536).collect();
        let mut w = SafetensorsWriter::new();
        w.add("a", &[2, 3], TensorData::F32(&a));
        w.add("b", &[2], TensorData::I32(&b));
        w.add("c", &[3], TensorData::U8(&c));
        w.add("d", &[5], TensorData::F32AsU16Parts(vec![&d0, &d1]));
        // Past one block of the narrowing buffer, in two parts.
        let (e0, e1) = e.split_at(40_000);
        w.add("e", &[70_000], TensorData::U32AsU16Parts(vec![e0, e1]));
        w.metadata("views", "[]".into());
        w.write(&p).unwrap();
        let mut f = SafetensorsFile::open(&p).unwrap();
        assert_eq!(f.metadata("views"), Some("[]"));
        assert_eq!(f.read_f32("a").unwrap(), (vec![2, 3], a.to_vec()));
        assert_eq!(f.read_i64("b").unwrap(), (vec![2], vec![1, -5]));
        assert_eq!(f.read_i64("c").unwrap().1, vec![0, 1, 1]);
        assert_eq!(f.read_i64("d").unwrap().1, vec![0, 65535, 7, 2, 9]);
        let (shape, got) = f.read_i64("e").unwrap();
        assert_eq!(shape, vec![70_000]);
        assert!(got.iter().zip(&e).all(|(&g, &x)| g == i64::from(x)));
        assert_eq!(got[65_536], 0);
        let err = f
            .read_f32_shaped("a", &[Some(3), None])
            .unwrap_err()
            .to_string();
        assert!(err.contains("shape [2, 3], expected [3, *]"), "{err}");
        let err = f.read_f32("missing").unwrap_err().to_string();
        assert!(err.contains("has no tensor `missing`"), "{err}");
    }

    /// Tensors of every kind at odd offsets, empty ones among them, past one direct-I/O segment
    /// in all: the file is the header followed by each tensor's little-endian bytes (made here
    /// value by value), around the page cache as through it, and from segments of any size.
    #[cfg(unix)]
    #[test]
    fn direct_and_buffered_writes_give_the_bytes_of_each_tensor() {
        let dir = tempfile::tempdir().unwrap();
        let floats: Vec<f32> = (0..1_500_000).map(|i| i as f32 * 0.25 - 7.0).collect();
        let (f0, f1) = floats.split_at(700_001);
        let pixels: Vec<f32> = (0..900_001).map(|i| (i % 65_536) as f32).collect();
        let (p0, p1) = pixels.split_at(3);
        let counts: Vec<u32> = (0..800_003).map(|i| i * 7 % 65_536).collect();
        let words: Vec<u32> = (0..300_001u32)
            .map(|i| i.wrapping_mul(2_654_435_761))
            .collect();
        let (w0, w1) = words.split_at(5);
        let ints: Vec<i32> = (0..1001).map(|i| i * -3).collect();
        let bytes = [9u8, 8, 7, 6, 5];
        let le = |v: &[u32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let f32s = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let u16s = |v: Vec<u16>| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        // In name order, as the writer lays them out.
        let expected: Vec<Vec<u8>> = vec![
            Vec::new(),
            bytes.to_vec(),
            f32s(&floats),
            u16s(pixels.iter().map(|&x| x as u16).collect()),
            Vec::new(),
            u16s(counts.iter().map(|&x| x as u16).collect()),
            ints.iter().flat_map(|x| x.to_le_bytes()).collect(),
            f32s(&floats[..5]),
            le(&words),
            le(&words[..7]),
        ];
        let make = || {
            let mut w = SafetensorsWriter::new();
            w.add("a_empty", &[0, 3], TensorData::F32(&[]));
            w.add("b_bytes", &[5], TensorData::U8(&bytes));
            w.add(
                "c_parts",
                &[floats.len()],
                TensorData::F32Parts(vec![f0, &[], f1]),
            );
            w.add(
                "d_pixels",
                &[pixels.len()],
                TensorData::F32AsU16Parts(vec![p0, p1]),
            );
            w.add("e_empty", &[0], TensorData::U32Parts(vec![]));
            w.add(
                "f_counts",
                &[counts.len()],
                TensorData::U32AsU16Parts(vec![&counts]),
            );
            w.add("g_ints", &[ints.len()], TensorData::I32(&ints));
            w.add("h_floats", &[5], TensorData::F32(&floats[..5]));
            w.add(
                "i_words",
                &[words.len()],
                TensorData::U32Parts(vec![w0, w1]),
            );
            w.add("j_words", &[7], TensorData::U32(&words[..7]));
            w.metadata("views", "[]".into());
            w
        };
        for direct in [false, true] {
            let p = dir.path().join(format!("{direct}.safetensors"));
            let mut w = make();
            if direct {
                w.direct_io();
            }
            w.write(&p).unwrap();
            let file = std::fs::read(&p).unwrap();
            let head = 8 + u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
            let want: Vec<u8> = file[..head]
                .iter()
                .copied()
                .chain(expected.iter().flatten().copied())
                .collect();
            assert!(file.len() > crate::io::direct::SEGMENT);
            assert!(file == want, "direct {direct}: the bytes differ");
            let mut f = SafetensorsFile::open(&p).unwrap();
            assert_eq!(f.read_f32("c_parts").unwrap().1, floats);
            assert_eq!(f.read_f32("a_empty").unwrap(), (vec![0, 3], vec![]));
        }

        // Every split into segments, of sizes that cut values and tensors anywhere.
        let file = std::fs::read(dir.path().join("false.safetensors")).unwrap();
        let head_len = 8 + u64::from_le_bytes(file[..8].try_into().unwrap()) as usize;
        let mut w = make();
        w.tensors.sort_by(|a, b| a.0.cmp(&b.0));
        let mut at = head_len;
        let placed: Vec<(Range<usize>, &TensorData)> = w
            .tensors
            .iter()
            .map(|(_, _, d)| {
                at += d.byte_len();
                (at - d.byte_len()..at, d)
            })
            .collect();
        for segment in [1usize, 3, 7, 4096, 1 << 20] {
            let mut out = vec![0u8; file.len()];
            for (k, buf) in out.chunks_mut(segment).enumerate() {
                fill_segment(&file[..head_len], &placed, k * segment, buf).unwrap();
            }
            assert!(out == file, "segments of {segment} bytes");
        }
    }

    /// Files must open in every other safetensors reader, and theirs in ours: checked both ways
    /// against the reference implementation's crate.
    #[test]
    fn compatible_with_the_reference_implementation() {
        use safetensors::tensor::{Dtype, SafeTensors, TensorView};
        let dir = tempfile::tempdir().unwrap();
        // Ours -> theirs, with a U8 tensor first so that later offsets are not 4-aligned.
        let p = dir.path().join("ours.safetensors");
        let a = [1.5f32, -2.0, 3.25];
        let b = [7i32, -9];
        let mut w = SafetensorsWriter::new();
        w.add("a_bytes", &[3], TensorData::U8(&[1, 2, 3]));
        w.add("b_floats", &[3], TensorData::F32(&a));
        w.add("c_ints", &[1, 2], TensorData::I32(&b));
        w.metadata("views", "[]".into());
        w.write(&p).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let t = st.tensor("b_floats").unwrap();
        assert_eq!((t.dtype(), t.shape()), (Dtype::F32, &[3usize][..]));
        let got: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(got, a);
        assert_eq!(st.tensor("c_ints").unwrap().shape(), &[1, 2]);
        let (_, meta) = SafeTensors::read_metadata(&bytes).unwrap();
        assert_eq!(meta.metadata().as_ref().unwrap()["views"], "[]");
        // Theirs -> ours.
        let half: Vec<u8> = [0x3c00u16, 0xc000]
            .iter()
            .flat_map(|h| h.to_le_bytes())
            .collect();
        let floats: Vec<u8> = a.iter().flat_map(|x| x.to_le_bytes()).collect();
        let data = vec![
            ("h", TensorView::new(Dtype::F16, vec![2], &half).unwrap()),
            (
                "f",
                TensorView::new(Dtype::F32, vec![3, 1], &floats).unwrap(),
            ),
        ];
        let theirs = dir.path().join("theirs.safetensors");
        std::fs::write(&theirs, safetensors::tensor::serialize(data, None).unwrap()).unwrap();
        let mut f = SafetensorsFile::open(&theirs).unwrap();
        assert_eq!(f.read_f32("h").unwrap(), (vec![2], vec![1.0, -2.0]));
        assert_eq!(f.read_f32("f").unwrap(), (vec![3, 1], a.to_vec()));
    }

    #[test]
    fn garbage_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.safetensors");
        std::fs::write(&p, b"hello").unwrap();
        let err = SafetensorsFile::open(&p).err().unwrap().to_string();
        assert!(
            err.contains("bad.safetensors") && err.contains("not a safetensors file"),
            "{err}"
        );
    }

    /// A file with `header` (JSON) and `data` bytes.
    fn raw(dir: &Path, header: &str, data: &[u8]) -> std::path::PathBuf {
        let p = dir.join("raw.safetensors");
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(data);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    /// Why a file of `header` and `n` zero bytes does not open ("" when it opens).
    fn open_error(dir: &Path, header: &str, n: usize) -> String {
        SafetensorsFile::open(&raw(dir, header, &vec![0u8; n]))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    }

    #[test]
    fn overlapping_or_holed_data_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let err = |h: &str, n: usize| open_error(dir.path(), h, n);
        let two = |a: [u64; 2], b: [u64; 2]| {
            format!(
                r#"{{"a": {{"dtype": "F32", "shape": [2], "data_offsets": [{}, {}]}}, "b": {{"dtype": "F32", "shape": [2], "data_offsets": [{}, {}]}}}}"#,
                a[0], a[1], b[0], b[1]
            )
        };
        assert_eq!(err(&two([0, 8], [8, 16]), 16), "");
        let e = err(&two([0, 8], [4, 12]), 16);
        assert!(e.contains("tensor `b`") && e.contains("overlaps"), "{e}");
        let e = err(&two([0, 8], [0, 8]), 16);
        assert!(e.contains("overlaps"), "{e}");
        let e = err(&two([0, 8], [12, 20]), 20);
        assert!(e.contains("leaves a hole"), "{e}");
        let e = err(&two([0, 8], [8, 16]), 20);
        assert!(e.contains("4 bytes after the last tensor"), "{e}");
        // An empty tensor of sane sizes reads (the caller judges "no views"); absurd ones do not.
        let empty = r#"{"p": {"dtype": "F32", "shape": [0, 392, 518, 3], "data_offsets": [0, 0]}}"#;
        assert_eq!(err(empty, 0), "");
        let absurd =
            r#"{"p": {"dtype": "F32", "shape": [0, 99999999999], "data_offsets": [0, 0]}}"#;
        assert!(err(absurd, 0).contains("larger than the file could hold"));
    }

    /// The crate parses the header; where it refuses one, the message still names the tensor
    /// and the reason, and dtypes it knows but nothing here converts are refused on opening.
    #[test]
    fn refused_headers_name_the_tensor() {
        let dir = tempfile::tempdir().unwrap();
        let err = |h: &str, n: usize| open_error(dir.path(), h, n);
        let e = err(
            r#"{"a": {"dtype": "F8_E4M3", "shape": [2], "data_offsets": [0, 2]}}"#,
            2,
        );
        assert!(e.contains("tensor `a`: unsupported dtype F8_E4M3"), "{e}");
        let e = err(r#"{"a": {"dtype": "F32", "data_offsets": [0, 8]}}"#, 8);
        assert!(e.contains("tensor `a`: missing field `shape`"), "{e}");
        let e = err(
            r#"{"a": {"dtype": "F32", "shape": [3], "data_offsets": [0, 8]}}"#,
            8,
        );
        assert!(
            e.contains("tensor `a`: data_offsets do not match its shape"),
            "{e}"
        );
        let e = err(
            r#"{"a": {"dtype": "F32", "shape": [2], "data_offsets": [0, 8]}}"#,
            4,
        );
        assert!(
            e.contains("tensor `a`: data_offsets do not match its shape or lie outside the file"),
            "{e}"
        );
        let e = err(r#"{"__metadata__": {"n": 3}}"#, 0);
        assert!(e.contains("not a readable safetensors header"), "{e}");
        let empty = dir.path().join("empty.safetensors");
        std::fs::write(&empty, b"").unwrap();
        let e = SafetensorsFile::open(&empty).err().unwrap().to_string();
        assert!(e.contains("shorter than its 8-byte header length"), "{e}");
    }

    /// Tensors are copied out of the map at any offset, also where it is not 4-aligned.
    #[test]
    fn split_reads_unaligned_tensors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.safetensors");
        let a: Vec<f32> = (0..6).map(|i| i as f32 + 0.5).collect();
        let mut w = SafetensorsWriter::new();
        w.add("a_byte", &[1], TensorData::U8(&[9]));
        w.add("b", &[3, 2], TensorData::F32(&a));
        w.write(&p).unwrap();
        let mut f = SafetensorsFile::open(&p).unwrap();
        let (shape, parts) = f.read_f32_split("b").unwrap();
        assert_eq!(shape, vec![3, 2]);
        let parts: Vec<&[f32]> = parts.iter().map(|p| &p[..]).collect();
        assert_eq!(parts, [[0.5, 1.5], [2.5, 3.5], [4.5, 5.5]]);
        assert_eq!(f.read_f32("b").unwrap().1, a);
        assert!(
            !f.read_floats("b").unwrap().1.is_lent(),
            "offset 1 is copied"
        );
    }

    /// An aligned f32 tensor is lent from the map (no copy), and its values outlive the file
    /// handle; other dtypes are converted into buffers of their own.
    #[test]
    fn aligned_f32_tensors_are_lent_from_the_map() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("l.safetensors");
        let a: Vec<f32> = (0..6).map(|i| i as f32 - 2.25).collect();
        let mut w = SafetensorsWriter::new();
        w.add("a", &[3, 2], TensorData::F32(&a));
        w.add("b", &[2], TensorData::I32(&[4, 5]));
        w.write(&p).unwrap();
        let mut f = SafetensorsFile::open(&p).unwrap();
        let (shape, whole) = f.read_floats("a").unwrap();
        let (_, parts) = f.read_f32_split("a").unwrap();
        drop(f);
        assert_eq!(shape, vec![3, 2]);
        assert!(whole.is_lent());
        assert_eq!(&whole[..], &a[..]);
        assert!(parts.iter().all(|p| p.is_lent()));
        assert_eq!(&parts[2][..], &[1.75, 2.75]);
        let mut f = SafetensorsFile::open(&p).unwrap();
        let e = f.read_floats("b").unwrap_err().to_string();
        assert!(
            e.contains("tensor `b` is I32, expected a float type"),
            "{e}"
        );
    }
}
