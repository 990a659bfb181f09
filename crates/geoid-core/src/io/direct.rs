//! Writing a large file around the page cache (`O_DIRECT`), in aligned segments filled in
//! parallel.
//!
//! A buffered write copies every byte into fresh page-cache pages and leaves them dirty for the
//! kernel to write out later. On the 2-core development VM that costs more than the disk: 1 GiB
//! of zeros takes 1.3-1.8 s buffered and 0.3-0.4 s direct (`dd bs=4M`, three alternated runs),
//! fresh memory costs about 1.2 ms per MB there, and a process that writes soon after another
//! one's 1.4 GB consensus file waits on the kernel's dirty-page limit. The consensus file is
//! read once later, by `geoid guide` or `geoid eval`, so keeping it in the page cache buys
//! little. Where the filesystem refuses direct I/O (tmpfs on older kernels, some network
//! filesystems, other systems than Linux) the caller writes through the page cache instead.

use std::fs::File;
use std::io;

use rayon::prelude::*;

/// Alignment of a direct write's memory, file offset and length: the logical block size of
/// every common device is 512 or 4096 bytes.
const ALIGN: usize = 4096;

/// Bytes per segment: each is filled in memory, then written with one call.
pub(crate) const SEGMENT: usize = 8 << 20;

/// Writes the `total` bytes that `fill(offset, buf)` produces (`buf` is the file's bytes from
/// `offset`, at most `segment` of them, to be filled completely) into `file` from offset 0
/// around the page cache, segments in parallel. `Ok(false)`: the filesystem refused (the flag,
/// or an aligned write), and the file is left empty for the caller to write through the page
/// cache. `O_DIRECT` is off again on every return.
pub(crate) fn write_file<F>(file: &File, total: u64, segment: usize, fill: F) -> io::Result<bool>
where
    F: Fn(u64, &mut [u8]) -> io::Result<()> + Sync,
{
    let Ok(direct) = Direct::on(file) else {
        return Ok(false);
    };
    match write_segments(file, total, segment, &fill) {
        Ok(()) => {
            direct.off()?;
            Ok(true)
        }
        // The filesystem took the flag but not the write (its alignment rules are stricter).
        Err(e) if e.raw_os_error() == Some(libc::EINVAL) => {
            tracing::debug!("direct write refused ({e}); writing through the page cache");
            direct.off()?;
            // The padded last segment may already lie past `total`.
            file.set_len(0)?;
            Ok(false)
        }
        Err(e) => Err(e),
    }
}

/// `O_DIRECT` set on a file for as long as this lives.
struct Direct<'f>(&'f File);

impl<'f> Direct<'f> {
    fn on(file: &'f File) -> io::Result<Self> {
        set_direct(file, true)?;
        Ok(Direct(file))
    }

    /// Clears the flag, reporting a failure (the drop would swallow it).
    fn off(self) -> io::Result<()> {
        let file = self.0;
        std::mem::forget(self);
        set_direct(file, false)
    }
}

impl Drop for Direct<'_> {
    fn drop(&mut self) {
        let _ = set_direct(self.0, false);
    }
}

/// Sets or clears `O_DIRECT` on an open file.
#[cfg(target_os = "linux")]
fn set_direct(file: &File, on: bool) -> io::Result<()> {
    use std::os::fd::AsRawFd;
    let fd = file.as_raw_fd();
    // SAFETY: F_GETFL / F_SETFL on a descriptor this process holds open; no memory is passed.
    let flags = unsafe { libc::fcntl(fd, libc::F_GETFL) };
    if flags < 0 {
        return Err(io::Error::last_os_error());
    }
    let flags = if on {
        flags | libc::O_DIRECT
    } else {
        flags & !libc::O_DIRECT
    };
    // SAFETY: as above.
    if unsafe { libc::fcntl(fd, libc::F_SETFL, flags) } < 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Other systems spell it differently (macOS: `F_NOCACHE`); they write through the page cache.
#[cfg(not(target_os = "linux"))]
fn set_direct(_: &File, _: bool) -> io::Result<()> {
    Err(io::ErrorKind::Unsupported.into())
}

/// The segments written at their offsets, each padded with zeros to a whole number of aligned
/// blocks (so the last one too), and the file cut to `total` after.
fn write_segments<F>(file: &File, total: u64, segment: usize, fill: &F) -> io::Result<()>
where
    F: Fn(u64, &mut [u8]) -> io::Result<()> + Sync,
{
    use std::os::unix::fs::FileExt;
    assert!(segment > 0 && segment.is_multiple_of(ALIGN));
    let count = total.div_ceil(segment as u64);
    // No larger than the file: a small file gets a small buffer.
    let size = segment.min((total as usize).next_multiple_of(ALIGN));
    (0..count).into_par_iter().try_for_each_init(
        || vec![Block([0; ALIGN]); size / ALIGN],
        |blocks, k| {
            let at = k * segment as u64;
            let len = (total - at).min(segment as u64) as usize;
            let bytes: &mut [u8] = bytemuck::cast_slice_mut(blocks);
            fill(at, &mut bytes[..len])?;
            let padded = len.next_multiple_of(ALIGN);
            bytes[len..padded].fill(0);
            file.write_all_at(&bytes[..padded], at)
        },
    )?;
    file.set_len(total)
}

/// [`ALIGN`] bytes at an address aligned to it: a `Vec` of these is a direct write's buffer.
#[derive(Clone, Copy)]
#[repr(C, align(4096))]
struct Block([u8; ALIGN]);

// SAFETY: one byte array and nothing else; its size (4096) is a multiple of its alignment, so
// there is no padding, and any bytes, zeros included, are a valid value.
unsafe impl bytemuck::Zeroable for Block {}
// SAFETY: as above; `Copy` and `'static`.
unsafe impl bytemuck::Pod for Block {}

#[cfg(test)]
mod tests {
    use super::*;

    fn expect(at: u64) -> u8 {
        (at.wrapping_mul(2_654_435_761) >> 7) as u8
    }

    fn fill(at: u64, buf: &mut [u8]) -> io::Result<()> {
        for (i, b) in buf.iter_mut().enumerate() {
            *b = expect(at + i as u64);
        }
        Ok(())
    }

    fn contents(file: &File) -> Vec<u8> {
        let mut got = Vec::new();
        io::Read::read_to_end(&mut &*file, &mut got).unwrap();
        got
    }

    fn assert_holds_the_fill(file: &File, total: u64, what: &str) {
        let got = contents(file);
        assert_eq!(got.len() as u64, total, "{what}");
        let first_wrong = got
            .iter()
            .enumerate()
            .position(|(i, &b)| b != expect(i as u64));
        assert_eq!(first_wrong, None, "{what}");
    }

    #[cfg(target_os = "linux")]
    fn is_direct(file: &File) -> bool {
        use std::os::fd::AsRawFd;
        // SAFETY: F_GETFL on an open descriptor.
        let flags = unsafe { libc::fcntl(file.as_raw_fd(), libc::F_GETFL) };
        flags & libc::O_DIRECT != 0
    }
    #[cfg(not(target_os = "linux"))]
    fn is_direct(_: &File) -> bool {
        false
    }

    const TOTALS: [u64; 5] = [0, 1, 4095, 4096, 3 * 8192 + 17];

    /// The segments' padding and the final cut give exactly what `fill` gave, at every segment
    /// boundary and for lengths that are no multiple of the alignment (on a file without the
    /// flag, so on every filesystem).
    #[test]
    fn segments_make_the_bytes_of_the_fill() {
        for total in TOTALS {
            let file = tempfile::tempfile().unwrap();
            write_segments(&file, total, 8192, &fill).unwrap();
            assert_holds_the_fill(&file, total, &format!("{total} bytes"));
        }
    }

    /// Around the page cache where this filesystem allows, else an empty file; the flag is off
    /// after either.
    #[test]
    fn a_direct_write_holds_the_fill_or_leaves_the_file_empty() {
        for total in TOTALS {
            let file = tempfile::tempfile().unwrap();
            let direct = write_file(&file, total, 8192, fill).unwrap();
            assert!(!is_direct(&file));
            let what = format!("{total} bytes, direct {direct}");
            match direct {
                true => assert_holds_the_fill(&file, total, &what),
                false => assert_eq!(contents(&file).len(), 0, "{what}"),
            }
        }
    }

    /// A write refused with `EINVAL` (as from a device with stricter alignment; here from the
    /// fill, once the first segment may be on disk) is no error: the file is emptied and the
    /// flag cleared for the caller's write through the page cache.
    #[test]
    fn a_refused_write_leaves_an_empty_file_without_the_flag() {
        let file = tempfile::tempfile().unwrap();
        let refuse_later = |at: u64, buf: &mut [u8]| match at {
            0 => fill(at, buf),
            _ => Err(io::Error::from_raw_os_error(libc::EINVAL)),
        };
        let direct = write_file(&file, 3 * 8192 + 5, 8192, refuse_later).unwrap();
        assert!(!direct);
        assert!(!is_direct(&file));
        assert_eq!(contents(&file).len(), 0);
    }

    #[test]
    fn an_error_of_the_fill_is_the_write_error_and_clears_the_flag() {
        let file = tempfile::tempfile().unwrap();
        let result = write_file(&file, 20_000, 8192, |at, _| {
            if at == 8192 {
                Err(io::Error::other("no second segment"))
            } else {
                Ok(())
            }
        });
        assert!(!is_direct(&file));
        match result {
            Err(e) => assert_eq!(e.to_string(), "no second segment"),
            // Only where this filesystem refuses the flag: the fill never ran.
            Ok(direct) => assert!(!direct),
        }
    }
}
