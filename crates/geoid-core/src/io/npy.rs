//! A minimal reader of NumPy `.npy` arrays (inside `.npz` archives).
//!
//! Only what the reference demos write is supported: a C-ordered array of one little-endian (or
//! single-byte) numeric dtype, header versions 1.0, 2.0 and 3.0. Every array is converted to f32
//! on reading, because everything downstream works in f32 and the inputs (VGGT predictions) are
//! f32 or lower precision anyway; integer and boolean arrays are accepted so that masks and
//! counts can be read through the same path.
//!
//! Layout of a `.npy` file: the magic `\x93NUMPY`, a major and a minor version byte, the header
//! length (u16 little-endian in version 1, u32 in versions 2 and 3), a Python dict literal
//! `{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }` padded with spaces and a
//! newline, then the raw data. An `.npz` is a zip archive (stored by `np.savez`, deflated by
//! `np.savez_compressed`) with one `<name>.npy` member per array.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use zip::result::ZipError;
use zip::ZipArchive;

use crate::error::{Error, Result};

/// The magic string every `.npy` file starts with.
const MAGIC: &[u8] = b"\x93NUMPY";

/// Largest header accepted. NumPy itself refuses headers over 10 000 bytes unless told
/// otherwise; a much larger "header" means the file is not what it claims to be.
const MAX_HEADER: usize = 1 << 20;

/// An array read from a `.npy` file, converted to f32.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// Dimensions; empty for a 0-d (scalar) array, which then holds one value.
    pub shape: Vec<usize>,
    /// The values in C (row-major) order.
    pub data: Vec<f32>,
}

/// The element types this reader converts. Byte order is checked separately, so these are the
/// little-endian (or byte-sized) forms only.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Dtype {
    F2,
    F4,
    F8,
    U1,
    I1,
    B1,
    I2,
    U2,
    I4,
    U4,
    I8,
    U8,
}

impl Dtype {
    fn size(self) -> usize {
        match self {
            Dtype::U1 | Dtype::I1 | Dtype::B1 => 1,
            Dtype::F2 | Dtype::I2 | Dtype::U2 => 2,
            Dtype::F4 | Dtype::I4 | Dtype::U4 => 4,
            Dtype::F8 | Dtype::I8 | Dtype::U8 => 8,
        }
    }

    /// Parses a NumPy type string such as `<f4`. Byte-sized types carry `|` (no byte order),
    /// but any order character is meaningless for them, so all are accepted.
    fn parse(descr: &str) -> std::result::Result<Dtype, String> {
        let supported = "supported: <f4, <f8, <f2, |u1, |i1, |b1, <i2, <u2, <i4, <u4, <i8, <u8";
        let mut chars = descr.chars();
        let (order, kind) = match chars.next() {
            Some(c @ ('<' | '>' | '|' | '=')) => (c, chars.as_str()),
            _ => (' ', descr),
        };
        let dtype = match kind {
            "f2" => Dtype::F2,
            "f4" => Dtype::F4,
            "f8" => Dtype::F8,
            "u1" => Dtype::U1,
            "i1" => Dtype::I1,
            "b1" => Dtype::B1,
            "i2" => Dtype::I2,
            "u2" => Dtype::U2,
            "i4" => Dtype::I4,
            "u4" => Dtype::U4,
            "i8" => Dtype::I8,
            "u8" => Dtype::U8,
            _ => return Err(format!("dtype `{descr}` is not supported ({supported})")),
        };
        if dtype.size() > 1 {
            match order {
                '<' => {}
                '>' => {
                    return Err(format!(
                        "dtype `{descr}` is big-endian, which this reader does not support; \
                         convert it with `a.astype(a.dtype.newbyteorder('<'))` before saving"
                    ))
                }
                // NumPy always writes an explicit order for multi-byte types; `=` (native) or a
                // bare code would depend on the writer's machine, so it is not guessed here.
                _ => {
                    return Err(format!(
                        "dtype `{descr}` has no explicit byte order; expected `<{kind}`"
                    ))
                }
            }
        }
        Ok(dtype)
    }

    fn convert(self, raw: &[u8]) -> Vec<f32> {
        fn le<const N: usize>(c: &[u8]) -> [u8; N] {
            let mut a = [0u8; N];
            a.copy_from_slice(c);
            a
        }
        let size = self.size();
        let it = raw.chunks_exact(size);
        match self {
            Dtype::F2 => it
                .map(|c| half::f16::from_le_bytes(le(c)).to_f32())
                .collect(),
            Dtype::F4 => it.map(|c| f32::from_le_bytes(le(c))).collect(),
            Dtype::F8 => it.map(|c| f64::from_le_bytes(le(c)) as f32).collect(),
            Dtype::U1 => raw.iter().map(|&b| b as f32).collect(),
            Dtype::I1 => raw.iter().map(|&b| b as i8 as f32).collect(),
            // NumPy writes booleans as 0/1, but any non-zero byte is true to it.
            Dtype::B1 => raw
                .iter()
                .map(|&b| if b != 0 { 1.0 } else { 0.0 })
                .collect(),
            Dtype::I2 => it.map(|c| i16::from_le_bytes(le(c)) as f32).collect(),
            Dtype::U2 => it.map(|c| u16::from_le_bytes(le(c)) as f32).collect(),
            Dtype::I4 => it.map(|c| i32::from_le_bytes(le(c)) as f32).collect(),
            Dtype::U4 => it.map(|c| u32::from_le_bytes(le(c)) as f32).collect(),
            Dtype::I8 => it.map(|c| i64::from_le_bytes(le(c)) as f32).collect(),
            Dtype::U8 => it.map(|c| u64::from_le_bytes(le(c)) as f32).collect(),
        }
    }
}

/// The parsed header of one array.
struct Header {
    dtype: Dtype,
    shape: Vec<usize>,
    /// Offset of the first data byte from the start of the file.
    data_start: usize,
}

/// Reads the fixed prefix (magic, version, header length). Returns `(prefix length, header
/// length, major version)`; `bytes` must hold at least the first 12 bytes when available.
fn parse_prefix(bytes: &[u8], what: &Path) -> Result<(usize, usize, u8)> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(Error::format(
            what,
            "not a NumPy .npy array: it does not start with \\x93NUMPY",
        ));
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (prefix, len) = match major {
        1 => (10, u16::from_le_bytes([bytes[8], bytes[9]]) as usize),
        2 | 3 if bytes.len() >= 12 => (
            12,
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
        ),
        2 | 3 => {
            return Err(Error::format(what, "truncated .npy header"));
        }
        _ => {
            return Err(Error::format(
                what,
                format!(
                    ".npy format version {major}.{minor} is not supported (1.0, 2.0 and 3.0 are)"
                ),
            ))
        }
    };
    if len > MAX_HEADER {
        return Err(Error::format(
            what,
            format!(
                ".npy header claims {len} bytes, more than the {MAX_HEADER} this reader accepts"
            ),
        ));
    }
    Ok((prefix, len, major))
}

/// Parses magic, version and the header dict. `bytes` must hold at least the whole header.
fn parse_header(bytes: &[u8], what: &Path) -> Result<Header> {
    let (prefix, len, major) = parse_prefix(bytes, what)?;
    let end = prefix + len;
    let raw = bytes.get(prefix..end).ok_or_else(|| {
        Error::format(
            what,
            format!("truncated .npy header: {len} bytes announced"),
        )
    })?;
    // Versions 1 and 2 declare the header latin-1, version 3 UTF-8. The keys and values that
    // matter are ASCII either way, so a lossy decode loses nothing this reader looks at.
    let text = if major == 3 {
        std::str::from_utf8(raw)
            .map_err(|_| Error::format(what, ".npy version 3 header is not UTF-8"))?
            .to_string()
    } else {
        raw.iter().map(|&b| b as char).collect()
    };
    let bad = |msg: String| Error::format(what, format!(".npy header `{}`: {msg}", text.trim()));
    let dict = match PyParser::new(&text).parse_all() {
        Ok(PyVal::Dict(d)) => d,
        Ok(_) => return Err(bad("not a dict".into())),
        Err(e) => return Err(bad(e)),
    };
    let get = |key: &str| dict.iter().find(|(k, _)| k == key).map(|(_, v)| v);
    let dtype = match get("descr") {
        Some(PyVal::Str(s)) => Dtype::parse(s).map_err(|e| Error::format(what, e))?,
        Some(_) => {
            return Err(Error::format(
                what,
                "structured (record) dtypes are not supported: save plain numeric arrays",
            ))
        }
        None => return Err(bad("no `descr` entry".into())),
    };
    match get("fortran_order") {
        Some(PyVal::Bool(false)) => {}
        Some(PyVal::Bool(true)) => {
            return Err(Error::format(
                what,
                "array is stored in Fortran (column-major) order, which this reader does not \
                 support; save `np.ascontiguousarray(a)` instead",
            ))
        }
        _ => return Err(bad("no boolean `fortran_order` entry".into())),
    }
    let shape = match get("shape") {
        Some(PyVal::Seq(items)) => items
            .iter()
            .map(|v| match v {
                PyVal::Int(n) => usize::try_from(*n).ok(),
                _ => None,
            })
            .collect::<Option<Vec<usize>>>()
            .ok_or_else(|| bad("`shape` is not a tuple of sizes".into()))?,
        _ => return Err(bad("no tuple `shape` entry".into())),
    };
    Ok(Header {
        dtype,
        shape,
        data_start: end,
    })
}

/// Reads a whole `.npy` file held in memory. `what` names it in messages (for an archive
/// member: the archive path joined with the member name).
pub fn read_npy(bytes: &[u8], what: &Path) -> Result<NpyArray> {
    let header = parse_header(bytes, what)?;
    let count = header
        .shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| Error::format(what, format!("shape {:?} is too large", header.shape)))?;
    let want = count
        .checked_mul(header.dtype.size())
        .ok_or_else(|| Error::format(what, format!("shape {:?} is too large", header.shape)))?;
    let data = &bytes[header.data_start.min(bytes.len())..];
    if data.len() != want {
        return Err(Error::format(
            what,
            format!(
                "holds {} data bytes, but shape {:?} of {} needs {want}: the file is truncated or corrupt",
                data.len(),
                header.shape,
                header.dtype.size(),
            ),
        ));
    }
    Ok(NpyArray {
        shape: header.shape,
        data: header.dtype.convert(data),
    })
}

/// A value of the Python literal subset that `.npy` headers use.
#[derive(Debug)]
enum PyVal {
    Str(String),
    Bool(bool),
    Int(i64),
    /// A tuple or a list.
    Seq(Vec<PyVal>),
    Dict(Vec<(String, PyVal)>),
}

/// A recursive-descent parser for that subset. Hand-written because the header is a Python
/// literal, not JSON (single quotes, `True`, tuples, trailing commas).
struct PyParser<'a> {
    s: &'a [u8],
    i: usize,
}

impl<'a> PyParser<'a> {
    fn new(text: &'a str) -> Self {
        PyParser {
            s: text.as_bytes(),
            i: 0,
        }
    }

    fn parse_all(mut self) -> std::result::Result<PyVal, String> {
        let v = self.value(0)?;
        self.skip_ws();
        if self.i != self.s.len() {
            return Err(format!("unexpected text at byte {}", self.i));
        }
        Ok(v)
    }

    fn skip_ws(&mut self) {
        while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
            self.i += 1;
        }
    }

    fn peek(&mut self) -> Option<u8> {
        self.skip_ws();
        self.s.get(self.i).copied()
    }

    fn value(&mut self, depth: usize) -> std::result::Result<PyVal, String> {
        // Headers nest two levels at most; a deep nesting is garbage, not a header.
        if depth > 16 {
            return Err("nested too deeply".into());
        }
        match self.peek() {
            Some(b'{') => {
                self.i += 1;
                let mut items = Vec::new();
                loop {
                    if self.peek() == Some(b'}') {
                        self.i += 1;
                        return Ok(PyVal::Dict(items));
                    }
                    let key = match self.value(depth + 1)? {
                        PyVal::Str(k) => k,
                        _ => return Err("dict key is not a string".into()),
                    };
                    if self.peek() != Some(b':') {
                        return Err(format!("expected `:` after key `{key}`"));
                    }
                    self.i += 1;
                    let v = self.value(depth + 1)?;
                    items.push((key, v));
                    match self.peek() {
                        Some(b',') => self.i += 1,
                        Some(b'}') => {}
                        _ => return Err("expected `,` or `}` in dict".into()),
                    }
                }
            }
            Some(open @ (b'(' | b'[')) => {
                let close = if open == b'(' { b')' } else { b']' };
                self.i += 1;
                let mut items = Vec::new();
                loop {
                    if self.peek() == Some(close) {
                        self.i += 1;
                        return Ok(PyVal::Seq(items));
                    }
                    items.push(self.value(depth + 1)?);
                    match self.peek() {
                        Some(b',') => self.i += 1,
                        Some(c) if c == close => {}
                        _ => return Err("expected `,` or a closing bracket".into()),
                    }
                }
            }
            Some(q @ (b'\'' | b'"')) => {
                self.i += 1;
                let start = self.i;
                while self.i < self.s.len() && self.s[self.i] != q {
                    // Escapes never occur in the values that matter; skip the escaped byte so
                    // that an escaped quote does not end the string early.
                    self.i += if self.s[self.i] == b'\\' { 2 } else { 1 };
                }
                if self.i >= self.s.len() {
                    return Err("unterminated string".into());
                }
                let text = String::from_utf8_lossy(&self.s[start..self.i]).into_owned();
                self.i += 1;
                Ok(PyVal::Str(text))
            }
            Some(c) if c.is_ascii_digit() || c == b'-' => {
                let start = self.i;
                self.i += 1;
                while self.i < self.s.len() && self.s[self.i].is_ascii_digit() {
                    self.i += 1;
                }
                let n = std::str::from_utf8(&self.s[start..self.i])
                    .ok()
                    .and_then(|t| t.parse::<i64>().ok())
                    .ok_or_else(|| "integer out of range".to_string())?;
                // Python 2 wrote long integers as `3L`.
                if self.s.get(self.i) == Some(&b'L') {
                    self.i += 1;
                }
                Ok(PyVal::Int(n))
            }
            Some(_) => {
                for (word, v) in [("True", true), ("False", false)] {
                    if self.s[self.i..].starts_with(word.as_bytes()) {
                        self.i += word.len();
                        return Ok(PyVal::Bool(v));
                    }
                }
                Err(format!("unexpected text at byte {}", self.i))
            }
            None => Err("unexpected end".into()),
        }
    }
}

/// An open `.npz` archive.
pub struct NpzArchive {
    path: PathBuf,
    zip: ZipArchive<BufReader<File>>,
    names: Vec<String>,
}

/// Opens an `.npz` archive and lists its arrays.
pub fn open_npz(path: &Path) -> Result<NpzArchive> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let zip = ZipArchive::new(BufReader::new(file)).map_err(|e| zip_error(path, e))?;
    let mut names: Vec<String> = zip
        .file_names()
        .filter_map(|n| n.ok())
        .filter_map(|n| n.strip_suffix(".npy").map(str::to_string))
        .collect();
    names.sort();
    Ok(NpzArchive {
        path: path.to_path_buf(),
        zip,
        names,
    })
}

fn zip_error(path: &Path, e: ZipError) -> Error {
    match e {
        ZipError::Io(e) => Error::io(path, e),
        other => Error::format(path, format!("not a readable .npz (zip) archive: {other}")),
    }
}

impl NpzArchive {
    /// The archive this was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The array names (members `<name>.npy`, without the suffix), sorted.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Whether the archive holds array `name`.
    pub fn contains(&self, name: &str) -> bool {
        self.names.iter().any(|n| n == name)
    }

    /// The path used in messages about one member.
    fn member_path(&self, name: &str) -> PathBuf {
        self.path.join(format!("{name}.npy"))
    }

    /// The shape of array `name` from its header alone, or `None` if absent. Reads only the
    /// first bytes of the member, so checking the shape of a large array that is otherwise
    /// unused costs no memory.
    pub fn shape(&mut self, name: &str) -> Result<Option<Vec<usize>>> {
        let what = self.member_path(name);
        let mut member = match self.zip.by_name(&format!("{name}.npy")) {
            Ok(m) => m,
            Err(ZipError::FileNotFound) => return Ok(None),
            Err(e) => return Err(zip_error(&self.path, e)),
        };
        let mut buf = Vec::with_capacity(256);
        (&mut member)
            .take(12)
            .read_to_end(&mut buf)
            .map_err(|e| Error::io(&what, e))?;
        let (prefix, len, _) = parse_prefix(&buf, &what)?;
        let total = prefix + len;
        let more = total.saturating_sub(buf.len()) as u64;
        (&mut member)
            .take(more)
            .read_to_end(&mut buf)
            .map_err(|e| Error::io(&what, e))?;
        Ok(Some(parse_header(&buf, &what)?.shape))
    }

    /// Reads array `name` (member `<name>.npy`) converted to f32, or `None` if absent.
    pub fn read(&mut self, name: &str) -> Result<Option<NpyArray>> {
        let what = self.member_path(name);
        let mut member = match self.zip.by_name(&format!("{name}.npy")) {
            Ok(m) => m,
            Err(ZipError::FileNotFound) => return Ok(None),
            Err(e) => return Err(zip_error(&self.path, e)),
        };
        // The declared size is only a hint: a corrupt archive must not make us reserve
        // gigabytes up front, so the reservation is capped and the vector grows as needed.
        let hint = member.size().min(1 << 28) as usize;
        let mut bytes = Vec::with_capacity(hint);
        member
            .read_to_end(&mut bytes)
            .map_err(|e| Error::io(&what, e))?;
        read_npy(&bytes, &what).map(Some)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::io::Write;

    /// An `.npy` file as `np.save` lays it out: the header padded with spaces so that the data
    /// starts at a multiple of 64 bytes, ending in a newline.
    pub(crate) fn npy(
        descr: &str,
        fortran: bool,
        shape: &[usize],
        data: &[u8],
        major: u8,
    ) -> Vec<u8> {
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        let shape_text = match dims.len() {
            1 => format!("({},)", dims[0]),
            _ => format!("({})", dims.join(", ")),
        };
        let fortran = if fortran { "True" } else { "False" };
        let mut dict =
            format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape_text}, }}");
        let prefix = if major == 1 { 10 } else { 12 };
        while (prefix + dict.len() + 1) % 64 != 0 {
            dict.push(' ');
        }
        dict.push('\n');
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&[major, 0]);
        if major == 1 {
            out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        } else {
            out.extend_from_slice(&(dict.len() as u32).to_le_bytes());
        }
        out.extend_from_slice(dict.as_bytes());
        out.extend_from_slice(data);
        out
    }

    /// f32 values as little-endian bytes.
    pub(crate) fn f4(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// An `.npz` holding the given `.npy` files, stored or deflated.
    pub(crate) fn write_npz(path: &Path, members: &[(&str, Vec<u8>)], deflate: bool) {
        let method = if deflate {
            zip::CompressionMethod::Deflated
        } else {
            zip::CompressionMethod::Stored
        };
        let options = zip::write::SimpleFileOptions::default().compression_method(method);
        let mut z = zip::ZipWriter::new(File::create(path).unwrap());
        for (name, bytes) in members {
            z.start_file(format!("{name}.npy"), options).unwrap();
            z.write_all(bytes).unwrap();
        }
        z.finish().unwrap();
    }

    fn p() -> &'static Path {
        Path::new("t.npz/a.npy")
    }

    #[test]
    fn numpy_v1_f4_header_byte_for_byte() {
        // Exactly what numpy 2.4 `np.save` writes for np.array([[1.5, -2, 3.25], [0, 7, 8]],
        // '<f4'): magic, version 1.0, header length 0x76 = 118, data at byte 128.
        let mut bytes = b"\x93NUMPY\x01\x00\x76\x00".to_vec();
        let dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }";
        bytes.extend_from_slice(dict.as_bytes());
        bytes.extend(std::iter::repeat_n(b' ', 118 - dict.len() - 1));
        bytes.push(b'\n');
        assert_eq!(bytes.len(), 128);
        let values = [1.5f32, -2.0, 3.25, 0.0, 7.0, 8.0];
        bytes.extend(f4(&values));
        assert_eq!(bytes, npy("<f4", false, &[2, 3], &f4(&values), 1));
        let a = read_npy(&bytes, p()).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, values.to_vec());
    }

    #[test]
    fn f8_v2_header_and_scalar() {
        let data: Vec<u8> = [0.1f64, -1e300, 2.5]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let a = read_npy(&npy("<f8", false, &[3], &data, 2), p()).unwrap();
        assert_eq!(a.shape, vec![3]);
        assert_eq!(a.data, vec![0.1f32, f32::NEG_INFINITY, 2.5]);
        // A 0-d array: shape `()` and one value.
        let a = read_npy(&npy("<f8", false, &[], &7.25f64.to_le_bytes(), 3), p()).unwrap();
        assert_eq!((a.shape, a.data), (vec![], vec![7.25]));
    }

    #[test]
    fn integer_bool_and_half_dtypes() {
        let a = read_npy(&npy("|u1", false, &[2, 2], &[0, 1, 200, 255], 1), p()).unwrap();
        assert_eq!(a.data, vec![0.0, 1.0, 200.0, 255.0]);
        let a = read_npy(&npy("|b1", false, &[3], &[0, 1, 1], 1), p()).unwrap();
        assert_eq!(a.data, vec![0.0, 1.0, 1.0]);
        let i4: Vec<u8> = [-3i32, 70000]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        assert_eq!(
            read_npy(&npy("<i4", false, &[2], &i4, 1), p())
                .unwrap()
                .data,
            vec![-3.0, 70000.0]
        );
        let i8: Vec<u8> = [-5i64, 1 << 40]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        assert_eq!(
            read_npy(&npy("<i8", false, &[2], &i8, 1), p())
                .unwrap()
                .data,
            vec![-5.0, 1_099_511_627_776.0]
        );
        // Half: 1.0, -2.0, 0.333..., the smallest subnormal, +inf.
        let f2: Vec<u8> = [0x3c00u16, 0xc000, 0x3555, 0x0001, 0x7c00]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let a = read_npy(&npy("<f2", false, &[5], &f2, 1), p()).unwrap();
        assert_eq!(&a.data[..4], &[1.0, -2.0, 0.333_251_95, 5.960_464_5e-8]);
        assert!(a.data[4].is_infinite() && a.data[4] > 0.0);
    }

    #[test]
    fn fortran_big_endian_and_truncation_are_clear_errors() {
        let err = read_npy(&npy("<f4", true, &[2, 3], &f4(&[0.0; 6]), 1), p())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("t.npz/a.npy") && err.contains("Fortran"),
            "{err}"
        );
        let err = read_npy(&npy(">f4", false, &[1], &[0; 4], 1), p())
            .unwrap_err()
            .to_string();
        assert!(err.contains("big-endian"), "{err}");
        let err = read_npy(&npy("<c8", false, &[1], &[0; 8], 1), p())
            .unwrap_err()
            .to_string();
        assert!(err.contains("`<c8` is not supported"), "{err}");
        let err = read_npy(&npy("<f4", false, &[2, 3], &f4(&[0.0; 5]), 1), p())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("holds 20 data bytes") && err.contains("needs 24"),
            "{err}"
        );
        let err = read_npy(b"PK\x03\x04 not npy", p())
            .unwrap_err()
            .to_string();
        assert!(err.contains("not a NumPy .npy array"), "{err}");
        let mut v4 = npy("<f4", false, &[1], &[0; 4], 2);
        v4[6] = 4;
        let err = read_npy(&v4, p()).unwrap_err().to_string();
        assert!(err.contains("version 4.0 is not supported"), "{err}");
    }

    #[test]
    fn npz_stored_and_deflated() {
        let dir = tempfile::tempdir().unwrap();
        for deflate in [false, true] {
            let path = dir.path().join(format!("a{deflate}.npz"));
            let big: Vec<f32> = (0..1000).map(|i| i as f32 * 0.5).collect();
            write_npz(
                &path,
                &[
                    ("depth", npy("<f4", false, &[10, 100], &f4(&big), 1)),
                    ("mask", npy("|b1", false, &[2], &[1, 0], 1)),
                ],
                deflate,
            );
            let mut z = open_npz(&path).unwrap();
            assert_eq!(z.names(), &["depth".to_string(), "mask".to_string()]);
            assert!(z.contains("mask") && !z.contains("mask.npy"));
            assert_eq!(z.shape("depth").unwrap(), Some(vec![10, 100]));
            let a = z.read("depth").unwrap().unwrap();
            assert_eq!(a.shape, vec![10, 100]);
            assert_eq!(a.data[999], 499.5);
            assert_eq!(z.read("mask").unwrap().unwrap().data, vec![1.0, 0.0]);
            assert_eq!(z.read("missing").unwrap(), None);
            assert_eq!(z.shape("missing").unwrap(), None);
        }
        let bad = dir.path().join("bad.npz");
        std::fs::write(&bad, b"not a zip").unwrap();
        let err = open_npz(&bad).err().unwrap().to_string();
        assert!(
            err.contains("bad.npz") && err.contains("not a readable .npz"),
            "{err}"
        );
    }
}
