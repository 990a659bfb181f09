//! Reading and writing the safetensors format tensor by tensor.
//!
//! The format is an 8-byte little-endian header length, a JSON header (`name -> {dtype, shape,
//! data_offsets}` plus `__metadata__` of strings) and the raw little-endian data. Reading one
//! tensor at a time, straight from the file, keeps peak memory at the size of the tensors a
//! command needs rather than twice the file; that matters at 128 views (a 600 MB geometry file).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use serde_json::{Map as JsonMap, Value};

use crate::error::{Error, Result};
use crate::io::atomic::{write_atomic_with, Durability};

/// Largest header this reader accepts, as the reference implementation does (100 MB).
const MAX_HEADER: u64 = 100_000_000;

/// One tensor's entry in the header.
#[derive(Clone, Debug)]
pub struct TensorInfo {
    /// Safetensors dtype name (`F32`, `F16`, `BF16`, `F64`, `I32`, `I64`, `U8`, `BOOL`, ...).
    pub dtype: String,
    /// Dimensions.
    pub shape: Vec<usize>,
    begin: u64,
    end: u64,
}

/// An open safetensors file whose header has been read.
pub struct SafetensorsFile {
    path: PathBuf,
    file: File,
    data_start: u64,
    tensors: BTreeMap<String, TensorInfo>,
    metadata: BTreeMap<String, String>,
}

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
fn check_packed(path: &Path, tensors: &BTreeMap<String, TensorInfo>, data_len: u64) -> Result<()> {
    let mut spans: Vec<(u64, u64, &str)> = tensors
        .iter()
        .map(|(n, t)| (t.begin, t.end, n.as_str()))
        .collect();
    spans.sort_unstable();
    let mut at = 0;
    for (begin, end, name) in spans {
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

impl SafetensorsFile {
    /// Opens `path` and parses its header.
    pub fn open(path: &Path) -> Result<Self> {
        let mut file = File::open(path).map_err(|e| Error::io(path, e))?;
        let file_len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        let mut len_bytes = [0u8; 8];
        file.read_exact(&mut len_bytes).map_err(|_| {
            Error::format(
                path,
                "not a safetensors file: shorter than its 8-byte header length",
            )
        })?;
        let header_len = u64::from_le_bytes(len_bytes);
        if header_len > MAX_HEADER || 8 + header_len > file_len {
            return Err(Error::format(
                path,
                "not a safetensors file: the header length does not fit the file",
            ));
        }
        let mut header = vec![0u8; header_len as usize];
        file.read_exact(&mut header)
            .map_err(|e| Error::io(path, e))?;
        let json: JsonMap<String, Value> = serde_json::from_slice(&header)
            .map_err(|e| Error::format(path, format!("safetensors header is not JSON: {e}")))?;
        let data_start = 8 + header_len;
        let data_len = file_len - data_start;
        let mut tensors = BTreeMap::new();
        let mut metadata = BTreeMap::new();
        for (name, entry) in json {
            if name == "__metadata__" {
                if let Value::Object(m) = entry {
                    for (k, v) in m {
                        if let Value::String(s) = v {
                            metadata.insert(k, s);
                        }
                    }
                }
                continue;
            }
            let bad = |what: &str| Error::format(path, format!("tensor `{name}`: {what}"));
            let dtype = entry["dtype"]
                .as_str()
                .ok_or_else(|| bad("no dtype"))?
                .to_string();
            let shape: Vec<usize> = entry["shape"]
                .as_array()
                .ok_or_else(|| bad("no shape"))?
                .iter()
                .map(|d| d.as_u64().map(|d| d as usize))
                .collect::<Option<_>>()
                .ok_or_else(|| bad("shape is not a list of sizes"))?;
            let offs = entry["data_offsets"]
                .as_array()
                .filter(|a| a.len() == 2)
                .and_then(|a| Some((a[0].as_u64()?, a[1].as_u64()?)))
                .ok_or_else(|| bad("data_offsets is not [begin, end]"))?;
            let size =
                dtype_size(&dtype).ok_or_else(|| bad(&format!("unsupported dtype {dtype}")))?;
            // Checked: a corrupt header must not overflow into a size that happens to match.
            let bytes = shape
                .iter()
                .try_fold(size, |acc, &d| acc.checked_mul(d))
                .ok_or_else(|| bad("shape is too large"))?;
            // A zero-sized dimension beside absurd others would still ask for absurd buffers;
            // an empty tensor of sane sizes (no views) is the reader's to judge.
            let limit = if bytes == 0 {
                1 << 32
            } else {
                data_len.max(1) * 8
            };
            if shape.iter().any(|&d| d as u64 > limit) {
                return Err(bad("shape is larger than the file could hold"));
            }
            if offs.1 < offs.0 || offs.1 > data_len || (offs.1 - offs.0) as usize != bytes {
                return Err(bad(
                    "data_offsets do not match its shape or lie outside the file",
                ));
            }
            tensors.insert(
                name,
                TensorInfo {
                    dtype,
                    shape,
                    begin: offs.0,
                    end: offs.1,
                },
            );
        }
        check_packed(path, &tensors, data_len)?;
        Ok(SafetensorsFile {
            path: path.to_path_buf(),
            file,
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

    fn raw(&mut self, name: &str) -> Result<(TensorInfo, Vec<u8>)> {
        let info = self.info_or_err(name)?;
        let mut buf = vec![0u8; (info.end - info.begin) as usize];
        self.read_at(info.begin, &mut buf)?;
        Ok((info, buf))
    }

    /// A tensor converted to f32 (from F32, F16, BF16 or F64), with its shape.
    pub fn read_f32(&mut self, name: &str) -> Result<(Vec<usize>, Vec<f32>)> {
        let info = self.info_or_err(name)?;
        if info.dtype == "F32" {
            let mut data = vec![0f32; (info.end - info.begin) as usize / 4];
            self.read_at(info.begin, bytemuck::cast_slice_mut(&mut data))?;
            fix_endianness(&mut data);
            return Ok((info.shape, data));
        }
        let (info, buf) = self.raw(name)?;
        Ok((info.shape, self.convert_f32(name, &info.dtype, &buf)?))
    }

    /// A float tensor split along its first dimension, each slice read straight into its own
    /// buffer (no second copy of the whole tensor), with the shape.
    pub fn read_f32_split(&mut self, name: &str) -> Result<(Vec<usize>, Vec<Vec<f32>>)> {
        let info = self.info_or_err(name)?;
        let count: usize = info.shape.iter().product();
        let first = info.shape.first().copied().unwrap_or(0);
        if first == 0 {
            return Ok((info.shape, Vec::new()));
        }
        let per = count / first;
        if info.dtype != "F32" {
            let (shape, data) = self.read_f32(name)?;
            return Ok((
                shape,
                data.chunks_exact(per.max(1)).map(|c| c.to_vec()).collect(),
            ));
        }
        let mut out = Vec::with_capacity(first);
        for i in 0..first {
            let mut data = vec![0f32; per];
            self.read_at(
                info.begin + (i * per * 4) as u64,
                bytemuck::cast_slice_mut(&mut data),
            )?;
            fix_endianness(&mut data);
            out.push(data);
        }
        Ok((info.shape, out))
    }

    fn info_or_err(&self, name: &str) -> Result<TensorInfo> {
        self.tensors
            .get(name)
            .cloned()
            .ok_or_else(|| Error::format(&self.path, format!("has no tensor `{name}`")))
    }

    fn read_at(&mut self, offset: u64, buf: &mut [u8]) -> Result<()> {
        self.file
            .seek(SeekFrom::Start(self.data_start + offset))
            .and_then(|_| self.file.read_exact(buf))
            .map_err(|e| Error::io(&self.path, e))
    }

    fn convert_f32(&self, name: &str, dtype: &str, buf: &[u8]) -> Result<Vec<f32>> {
        Ok(match dtype {
            "F32" => buf
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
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
        Ok((info.shape, data))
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
    /// u16 data in several slices, written one after another.
    U16Parts(Vec<&'a [u16]>),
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
            TensorData::U16Parts(_) => "U16",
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
            TensorData::U16Parts(p) => p.iter().map(|d| d.len()).sum::<usize>() * 2,
        }
    }

    fn write_to<W: Write>(&self, w: &mut W) -> std::io::Result<()> {
        match self {
            TensorData::F32(d) => write_words(w, bytemuck::cast_slice(d))?,
            TensorData::I32(d) => write_words(w, bytemuck::cast_slice(d))?,
            TensorData::U32(d) => write_words(w, d)?,
            TensorData::U8(d) => w.write_all(d)?,
            TensorData::F32Parts(parts) => {
                for d in parts {
                    TensorData::F32(d).write_to(w)?;
                }
            }
            TensorData::U32Parts(parts) => {
                for d in parts {
                    TensorData::U32(d).write_to(w)?;
                }
            }
            TensorData::U16Parts(parts) => {
                for d in parts {
                    if cfg!(target_endian = "little") {
                        w.write_all(bytemuck::cast_slice(d))?;
                    } else {
                        let bytes: Vec<u8> = d.iter().flat_map(|v| v.to_le_bytes()).collect();
                        w.write_all(&bytes)?;
                    }
                }
            }
        }
        Ok(())
    }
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
#[derive(Default)]
pub struct SafetensorsWriter<'a> {
    tensors: Vec<(String, Vec<usize>, TensorData<'a>)>,
    metadata: BTreeMap<String, String>,
    durability: Durability,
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
        write_atomic_with(path, self.durability, |w| {
            w.write_all(&(header.len() as u64).to_le_bytes())?;
            w.write_all(&header)?;
            for (_, _, data) in &self.tensors {
                data.write_to(w)?;
            }
            Ok(())
        })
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
        let (d0, d1) = ([0u16, 65535], [7u16, 2, 9]);
        let mut w = SafetensorsWriter::new();
        w.add("a", &[2, 3], TensorData::F32(&a));
        w.add("b", &[2], TensorData::I32(&b));
        w.add("c", &[3], TensorData::U8(&c));
        w.add("d", &[5], TensorData::U16Parts(vec![&d0, &d1]));
        w.metadata("views", "[]".into());
        w.write(&p).unwrap();
        let mut f = SafetensorsFile::open(&p).unwrap();
        assert_eq!(f.metadata("views"), Some("[]"));
        assert_eq!(f.read_f32("a").unwrap(), (vec![2, 3], a.to_vec()));
        assert_eq!(f.read_i64("b").unwrap(), (vec![2], vec![1, -5]));
        assert_eq!(f.read_i64("c").unwrap().1, vec![0, 1, 1]);
        assert_eq!(f.read_i64("d").unwrap().1, vec![0, 65535, 7, 2, 9]);
        let err = f
            .read_f32_shaped("a", &[Some(3), None])
            .unwrap_err()
            .to_string();
        assert!(err.contains("shape [2, 3], expected [3, *]"), "{err}");
        let err = f.read_f32("missing").unwrap_err().to_string();
        assert!(err.contains("has no tensor `missing`"), "{err}");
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

    #[test]
    fn overlapping_or_holed_data_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let err = |h: &str, n: usize| {
            SafetensorsFile::open(&raw(dir.path(), h, &vec![0u8; n]))
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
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
}
