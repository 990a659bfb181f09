//! Reading NumPy `.npy` arrays (inside `.npz` archives) on the `npyz` crate.
//!
//! Every array is converted to f32 on reading, because everything downstream works in f32 and
//! the inputs (VGGT predictions) are f32 or lower precision anyway; integer and boolean arrays
//! are accepted so that masks and counts can be read through the same path. Supported: a
//! C-ordered array of one numeric dtype (either byte order), header versions 1.0, 2.0 and 3.0.
//!
//! Layout of a `.npy` file: the magic `\x93NUMPY`, a major and a minor version byte, the header
//! length (u16 little-endian in version 1, u32 in versions 2 and 3), a Python dict literal
//! `{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }` padded with spaces and a
//! newline, then the raw data. An `.npz` is a zip archive (stored by `np.savez`, deflated by
//! `np.savez_compressed`) with one `<name>.npy` member per array; the archive is read with the
//! `zip` crate rather than npyz's, which pins an old `zip`.
//!
//! The header is parsed here, with `py_literal` (the parser npyz itself uses), rather than by
//! `npyz::NpyHeader`: that multiplies the shape out unchecked and reserves whatever header
//! length a file claims, and hostile files must get an error, not a panic or a huge
//! allocation. npyz then decodes the elements (dtype strings, byte order, f16).

use std::fs::File;
use std::io::{self, BufReader, Read};
use std::path::{Path, PathBuf};

use npyz::{DType, Deserialize, TypeChar, TypeRead, TypeStr};
use py_literal::Value;
use zip::result::ZipError;
use zip::ZipArchive;

use crate::error::{Error, Result};

/// The magic string every `.npy` file starts with.
const MAGIC: &[u8] = b"\x93NUMPY";

/// Largest header accepted. NumPy itself refuses headers over 10 000 bytes unless told
/// otherwise; a much larger "header" means the file is not what it claims to be.
const MAX_HEADER: usize = 1 << 20;

/// Deepest bracket nesting accepted in a header. Real headers nest two levels (a structured
/// dtype, refused later with its own message, four). The literal parser backtracks over
/// unclosed brackets, three times longer per level (0.03 s at 7 levels, 1.5 s at 11, 13 s at
/// 13: a fuzzer's input once hung CI at 16), so garbage must not reach it deep.
const MAX_NESTING: usize = 6;

/// Most elements reserved up front from a header's claim. A corrupt archive must not make us
/// reserve gigabytes before any data arrives; past this the vector grows as data is read.
const MAX_RESERVE: usize = 1 << 26;

/// An array read from a `.npy` file, converted to f32.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// Dimensions; empty for a 0-d (scalar) array, which then holds one value.
    pub shape: Vec<usize>,
    /// The values in C (row-major) order.
    pub data: Vec<f32>,
}

/// An element type this reader converts to f32.
trait Element: Deserialize {
    fn to_f32(self) -> f32;
}

macro_rules! element_as {
    ($($t:ty),*) => {$(
        impl Element for $t {
            fn to_f32(self) -> f32 {
                self as f32
            }
        }
    )*};
}
element_as!(f64, i8, i16, i32, i64, u8, u16, u32, u64);

impl Element for f32 {
    fn to_f32(self) -> f32 {
        self
    }
}

impl Element for half::f16 {
    fn to_f32(self) -> f32 {
        half::f16::to_f32(self)
    }
}

impl Element for bool {
    fn to_f32(self) -> f32 {
        f32::from(u8::from(self))
    }
}

/// Reads `count` elements of one dtype from a stream, converted to f32.
type ReadValues = fn(&TypeStr, usize, &mut dyn Read) -> io::Result<Vec<f32>>;

fn read_as<T: Element>(dtype: &TypeStr, count: usize, r: &mut dyn Read) -> io::Result<Vec<f32>> {
    let reader = T::reader(&DType::new_scalar(dtype.clone()))
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))?;
    let mut out = Vec::with_capacity(count.min(MAX_RESERVE));
    for _ in 0..count {
        out.push(reader.read_one(&mut *r)?.to_f32());
    }
    Ok(out)
}

/// The reader for a dtype, or `None` if it is not a plain number.
fn values_reader(dtype: &TypeStr) -> Option<ReadValues> {
    use TypeChar::{Bool, Float, Int, Uint};
    Some(match (dtype.type_char(), dtype.size_field()) {
        (Float, 2) => read_as::<half::f16>,
        (Float, 4) => read_as::<f32>,
        (Float, 8) => read_as::<f64>,
        (Bool, 1) => read_as::<bool>,
        (Int, 1) => read_as::<i8>,
        (Int, 2) => read_as::<i16>,
        (Int, 4) => read_as::<i32>,
        (Int, 8) => read_as::<i64>,
        (Uint, 1) => read_as::<u8>,
        (Uint, 2) => read_as::<u16>,
        (Uint, 4) => read_as::<u32>,
        (Uint, 8) => read_as::<u64>,
        _ => return None,
    })
}

/// The parsed header of one array.
struct Header {
    dtype: TypeStr,
    read: ReadValues,
    shape: Vec<usize>,
    /// Element count, checked to fit in memory arithmetic.
    count: usize,
    /// Data bytes the shape needs.
    data_len: usize,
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
    let bad = |msg: &str| Error::format(what, format!(".npy header `{}`: {msg}", text.trim()));
    let mut depth = 0usize;
    for b in raw {
        match b {
            b'(' | b'[' | b'{' => depth += 1,
            b')' | b']' | b'}' => depth = depth.saturating_sub(1),
            _ => continue,
        }
        if depth > MAX_NESTING {
            return Err(bad("nested too deeply"));
        }
    }
    let dict = match text.trim().parse::<Value>() {
        Ok(Value::Dict(d)) => d,
        Ok(_) => return Err(bad("not a dict")),
        Err(e) => return Err(bad(&e.to_string())),
    };
    let get = |key: &str| {
        dict.iter()
            .find(|(k, _)| matches!(k, Value::String(k) if k == key))
            .map(|(_, v)| v)
    };
    let supported = "supported: <f4, <f8, <f2, |u1, |i1, |b1, <i2, <u2, <i4, <u4, <i8, <u8 \
                     (or their big-endian `>` forms)";
    let (dtype, read) = match get("descr") {
        Some(Value::String(descr)) => {
            let unsupported = || {
                Error::format(
                    what,
                    format!("dtype `{descr}` is not supported ({supported})"),
                )
            };
            let dtype: TypeStr = descr.parse().map_err(|_| unsupported())?;
            let read = values_reader(&dtype).ok_or_else(unsupported)?;
            (dtype, read)
        }
        Some(_) => {
            return Err(Error::format(
                what,
                "structured (record) dtypes are not supported: save plain numeric arrays",
            ))
        }
        None => return Err(bad("no `descr` entry")),
    };
    match get("fortran_order") {
        Some(Value::Boolean(false)) => {}
        Some(Value::Boolean(true)) => {
            return Err(Error::format(
                what,
                "array is stored in Fortran (column-major) order, which this reader does not \
                 support; save `np.ascontiguousarray(a)` instead",
            ))
        }
        _ => return Err(bad("no boolean `fortran_order` entry")),
    }
    let shape = match get("shape") {
        Some(Value::Tuple(items) | Value::List(items)) => items
            .iter()
            .map(|v| match v {
                Value::Integer(n) => usize::try_from(n).ok(),
                _ => None,
            })
            .collect::<Option<Vec<usize>>>()
            .ok_or_else(|| bad("`shape` is not a tuple of sizes"))?,
        _ => return Err(bad("no tuple `shape` entry")),
    };
    let too_large = || Error::format(what, format!("shape {shape:?} is too large"));
    let count = shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(too_large)?;
    let data_len = count
        .checked_mul(dtype.size_field() as usize)
        .ok_or_else(too_large)?;
    Ok(Header {
        dtype,
        read,
        shape,
        count,
        data_len,
        data_start: end,
    })
}

impl Header {
    /// Refuses data of another length than the shape needs, before any of it is read.
    fn check_len(&self, held: u64, what: &Path) -> Result<()> {
        if held == self.data_len as u64 {
            return Ok(());
        }
        Err(Error::format(
            what,
            format!(
                "holds {held} data bytes, but shape {:?} of {} needs {}: the file is truncated or corrupt",
                self.shape,
                self.dtype.size_field(),
                self.data_len,
            ),
        ))
    }

    fn read(self, r: &mut dyn Read, what: &Path) -> Result<NpyArray> {
        let data = (self.read)(&self.dtype, self.count, r).map_err(|e| match e.kind() {
            io::ErrorKind::InvalidData => Error::format(what, e.to_string()),
            _ => Error::io(what, e),
        })?;
        Ok(NpyArray {
            shape: self.shape,
            data,
        })
    }
}

/// Reads a whole `.npy` file held in memory. `what` names it in messages (for an archive
/// member: the archive path joined with the member name).
pub fn read_npy(bytes: &[u8], what: &Path) -> Result<NpyArray> {
    let header = parse_header(bytes, what)?;
    let mut data = &bytes[header.data_start.min(bytes.len())..];
    header.check_len(data.len() as u64, what)?;
    header.read(&mut data, what)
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

/// Reads the header of an archive member, leaving `member` at its first data byte.
fn member_header(member: &mut dyn Read, what: &Path) -> Result<Header> {
    let mut buf = Vec::with_capacity(256);
    member
        .take(12)
        .read_to_end(&mut buf)
        .map_err(|e| Error::io(what, e))?;
    let (prefix, len, _) = parse_prefix(&buf, what)?;
    let more = (prefix + len).saturating_sub(buf.len()) as u64;
    member
        .take(more)
        .read_to_end(&mut buf)
        .map_err(|e| Error::io(what, e))?;
    parse_header(&buf, what)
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

    /// The shape of array `name` from its header alone, or `None` if absent. Reads only the
    /// first bytes of the member, so checking the shape of a large array that is otherwise
    /// unused costs no memory.
    pub fn shape(&mut self, name: &str) -> Result<Option<Vec<usize>>> {
        let what = self.path.join(format!("{name}.npy"));
        let mut member = match self.zip.by_name(&format!("{name}.npy")) {
            Ok(m) => m,
            Err(ZipError::FileNotFound) => return Ok(None),
            Err(e) => return Err(zip_error(&self.path, e)),
        };
        Ok(Some(member_header(&mut member, &what)?.shape))
    }

    /// Reads array `name` (member `<name>.npy`) converted to f32, or `None` if absent.
    ///
    /// The elements are decoded straight from the (inflating) member stream, so the member's
    /// bytes are never held beside the array. Its declared size must match the shape before
    /// anything is read, and the stream must end where the array does (which also makes the
    /// zip crate check the member's CRC).
    pub fn read(&mut self, name: &str) -> Result<Option<NpyArray>> {
        let what = self.path.join(format!("{name}.npy"));
        let mut member = match self.zip.by_name(&format!("{name}.npy")) {
            Ok(m) => m,
            Err(ZipError::FileNotFound) => return Ok(None),
            Err(e) => return Err(zip_error(&self.path, e)),
        };
        let declared = member.size();
        let header = member_header(&mut member, &what)?;
        header.check_len(declared.saturating_sub(header.data_start as u64), &what)?;
        let mut stream = BufReader::new(member);
        let array = header.read(&mut stream, &what)?;
        let mut rest = [0u8; 1];
        match stream.read(&mut rest).map_err(|e| Error::io(&what, e))? {
            0 => Ok(Some(array)),
            _ => Err(Error::format(
                &what,
                "holds more data than its declared size: the archive is corrupt",
            )),
        }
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
    fn fortran_dtype_and_truncation_are_clear_errors() {
        let err = read_npy(&npy("<f4", true, &[2, 3], &f4(&[0.0; 6]), 1), p())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("t.npz/a.npy") && err.contains("Fortran"),
            "{err}"
        );
        // Big-endian arrays (`>f4`, as saved on a big-endian machine) are swapped by npyz.
        let be: Vec<u8> = [1.5f32, -2.0]
            .iter()
            .flat_map(|x| x.to_be_bytes())
            .collect();
        let a = read_npy(&npy(">f4", false, &[2], &be, 1), p()).unwrap();
        assert_eq!(a.data, vec![1.5, -2.0]);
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
        let err = read_npy(&npy("|b1", false, &[2], &[0, 2], 1), p())
            .unwrap_err()
            .to_string();
        assert!(err.contains("invalid value for bool: 2"), "{err}");
        // The header is a literal the parser recurses into: deep garbage stops before it.
        let mut deep = npy("<f4", false, &[1], &[0; 4], 1);
        deep[10..10 + 40].copy_from_slice(&[b'['; 40]);
        let err = read_npy(&deep, p()).unwrap_err().to_string();
        assert!(err.contains("nested too deeply"), "{err}");
        // Unclosed brackets make the parser backtrack, threefold per level: seven are refused
        // before it, six reach it (and fail there at once).
        let unclosed = |levels: usize| {
            let h = format!("{{'fortran_order': {}Fa", "{".repeat(levels - 1));
            let mut b = MAGIC.to_vec();
            b.extend_from_slice(&[1, 0]);
            b.extend_from_slice(&(h.len() as u16).to_le_bytes());
            b.extend_from_slice(h.as_bytes());
            read_npy(&b, p()).unwrap_err().to_string()
        };
        let err = unclosed(7);
        assert!(err.contains("nested too deeply"), "{err}");
        let err = unclosed(6);
        assert!(
            !err.contains("nested too deeply") && err.contains(".npy header"),
            "{err}"
        );
        let err = read_npy(&npy("<f4", false, &[1 << 40, 1 << 40], &[], 1), p())
            .unwrap_err()
            .to_string();
        assert!(err.contains("is too large"), "{err}");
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
        // A member whose declared size does not fit its shape is refused before it is read.
        let short = dir.path().join("short.npz");
        write_npz(
            &short,
            &[("a", npy("<f4", false, &[1000], &f4(&[1.0; 10]), 1))],
            true,
        );
        let err = open_npz(&short).unwrap().read("a").unwrap_err().to_string();
        assert!(
            err.contains("holds 40 data bytes, but shape [1000] of 4 needs 4000"),
            "{err}"
        );
        let bad = dir.path().join("bad.npz");
        std::fs::write(&bad, b"not a zip").unwrap();
        let err = open_npz(&bad).err().unwrap().to_string();
        assert!(
            err.contains("bad.npz") && err.contains("not a readable .npz"),
            "{err}"
        );
    }
}
