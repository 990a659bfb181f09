//! Writing a large file around the page cache (`O_DIRECT`), in aligned segments filled in
//! parallel.
//!
//! A buffered write copies every byte into fresh page-cache pages and leaves them dirty for the
//! kernel to write out later. On the 2-core development VM that costs more than the disk: 1 GiB
//! of zeros takes 1.3-1.8 s buffered and 0.3-0.4 s direct (`dd bs=4M`, three alternated runs),
//! fresh memory costs about 1.2 ms per MB there, and a process that writes soon after another
//! one's 1.4 GB consensus file waits on the kernel's dirty-page limit. The consensus file is
//! read once later, by `geoid guide` or `geoid eval`, so keeping it in the page cache buys
//! little. Where the filesystem refuses direct I/O (tmpfs, some network filesystems) the file
//! is written through the page cache instead, with the same bytes.

use std::fs::File;
use std::io;

use rayon::prelude::*;

/// Alignment of a direct write's memory, file offset and length: the logical block size of
/// every common device is 512 or 4096 bytes.
const ALIGN: usize = 4096;

/// Bytes per segment: each is filled in memory, then written with one call.
pub(crate) const SEGMENT: usize = 8 << 20;

/// Writes the `total` bytes that `fill(offset, buf)` produces (`buf` is the file's bytes from
/// `offset`, at most `segment` of them, to be filled completely) into `file` from offset 0,
/// segments in parallel, around the page cache if `try_direct` and the filesystem allows.
/// Returns whether it went around; `Ok(false)` means through the page cache, the same bytes.
pub(crate) fn write_file<F>(
    file: &File,
    total: u64,
    segment: usize,
    try_direct: bool,
    fill: F,
) -> io::Result<bool>
where
    F: Fn(u64, &mut [u8]) -> io::Result<()> + Sync,
{
    write_file_aligned(file, total, segment, ALIGN, try_direct, &fill)
}

/// [`write_file`] with the segments' memory, offsets and padded lengths aligned to `align`.
fn write_file_aligned<F>(
    file: &File,
    total: u64,
    segment: usize,
    align: usize,
    try_direct: bool,
    fill: &F,
) -> io::Result<bool>
where
    F: Fn(u64, &mut [u8]) -> io::Result<()> + Sync,
{
    if try_direct && set_direct(file, true).is_ok() {
        match write_segments(file, total, segment, align, fill) {
            // Cleared again: what the caller does with the file next need not be aligned.
            Ok(()) => return set_direct(file, false).map(|()| true),
            // The filesystem took the flag but not the write (its alignment rules are stricter).
            Err(e) if e.raw_os_error() == Some(libc::EINVAL) => {
                tracing::debug!("direct write refused ({e}); writing through the page cache");
                set_direct(file, false)?;
                file.set_len(0)?;
            }
            Err(e) => return Err(e),
        }
    }
    write_segments(file, total, segment, align, fill)?;
    Ok(false)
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
fn write_segments<F>(
    file: &File,
    total: u64,
    segment: usize,
    align: usize,
    fill: &F,
) -> io::Result<()>
where
    F: Fn(u64, &mut [u8]) -> io::Result<()> + Sync,
{
    use std::os::unix::fs::FileExt;
    assert!(segment > 0 && segment.is_multiple_of(align));
    let count = total.div_ceil(segment as u64);
    (0..count).into_par_iter().try_for_each_init(
        || AlignedBuffer::new(segment, align),
        |buf, k| {
            let at = k * segment as u64;
            let len = (total - at).min(segment as u64) as usize;
            let bytes = buf.bytes();
            fill(at, &mut bytes[..len])?;
            let padded = len.next_multiple_of(align);
            bytes[len..padded].fill(0);
            file.write_all_at(&bytes[..padded], at)
        },
    )?;
    file.set_len(total)
}

/// A zeroed buffer whose start is aligned to `align`.
struct AlignedBuffer {
    storage: Vec<u8>,
    len: usize,
    align: usize,
}

impl AlignedBuffer {
    fn new(len: usize, align: usize) -> Self {
        AlignedBuffer {
            storage: vec![0; len + align],
            len,
            align,
        }
    }

    fn bytes(&mut self) -> &mut [u8] {
        let skip = self.storage.as_ptr().align_offset(self.align);
        &mut self.storage[skip..skip + self.len]
    }
}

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

    fn assert_holds_the_fill(file: &File, total: u64, what: &str) {
        let mut got = Vec::new();
        io::Read::read_to_end(&mut &*file, &mut got).unwrap();
        assert_eq!(got.len() as u64, total, "{what}");
        let first_wrong = got
            .iter()
            .enumerate()
            .position(|(i, &b)| b != expect(i as u64));
        assert_eq!(first_wrong, None, "{what}");
    }

    /// The file holds exactly what `fill` gave, at every segment boundary and for a length that
    /// is no multiple of the alignment, whether or not this filesystem takes direct writes.
    #[test]
    fn segments_make_the_bytes_of_the_fill() {
        for total in [0u64, 1, 4095, 4096, 3 * 8192 + 17] {
            for try_direct in [false, true] {
                let file = tempfile::tempfile().unwrap();
                let direct = write_file(&file, total, 8192, try_direct, fill).unwrap();
                assert!(try_direct || !direct);
                let what = format!("{total} bytes, direct {direct}");
                assert_holds_the_fill(&file, total, &what);
            }
        }
    }

    /// Segments at offsets no device takes directly (1000 bytes, memory aligned to 8): where
    /// the filesystem refuses them, the file is written again through the page cache, whole.
    #[test]
    fn a_refused_direct_write_is_done_through_the_page_cache() {
        let file = tempfile::tempfile().unwrap();
        let total = 10_500;
        let direct = write_file_aligned(&file, total, 1000, 8, true, &fill).unwrap();
        assert_holds_the_fill(&file, total, &format!("direct {direct}"));
    }

    #[test]
    fn an_error_of_the_fill_is_the_write_error() {
        let file = tempfile::tempfile().unwrap();
        let err = write_file(&file, 20_000, 8192, true, |at, _| {
            if at == 8192 {
                Err(io::Error::other("no second segment"))
            } else {
                Ok(())
            }
        })
        .unwrap_err();
        assert_eq!(err.to_string(), "no second segment");
    }
}
