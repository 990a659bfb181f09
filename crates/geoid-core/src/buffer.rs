//! f32 values that are either owned or borrowed from a buffer someone else keeps alive.
//!
//! Geometry and prediction maps are tens to hundreds of MB. A caller that already holds them in
//! memory (a NumPy array in the Python package) lends them instead of copying them: the consensus
//! then reads the caller's memory directly, and only what it writes is ever allocated here.
//! Writing through a borrowed buffer copies it first (copy on write), so a lender's memory is
//! never changed.

use std::fmt;
use std::ops::{Deref, DerefMut, Range};
use std::sync::Arc;

/// Memory that lends its f32 values for as long as it lives.
///
/// # Safety
/// `values` must return the same slice (address and length) on every call, and nothing may write
/// to that memory while the source is alive. A lender that cannot enforce the second rule itself
/// (the Python package's NumPy arrays) hands it on to its caller and says so where it lends.
pub unsafe trait Lender: Send + Sync {
    /// The lent values.
    fn values(&self) -> &[f32];
}

/// Owned or lent f32 values; reads as a `[f32]`.
#[derive(Clone)]
pub struct Floats {
    repr: Repr,
}

#[derive(Clone)]
enum Repr {
    Owned(Vec<f32>),
    /// `ptr..ptr + len` lies within `lender`'s values, taken once so that a read costs what a
    /// `Vec`'s does (no call through the trait object in hot loops).
    Lent {
        lender: Arc<dyn Lender>,
        ptr: *const f32,
        len: usize,
    },
}

// SAFETY: the lent memory is immutable while `lender` (Send + Sync) lives, and it lives as long
// as the pointer is held; owned values are a plain Vec.
unsafe impl Send for Repr {}
// SAFETY: as above; no interior mutability.
unsafe impl Sync for Repr {}

impl Floats {
    /// All values of `lender`, without a copy.
    pub fn lent(lender: Arc<dyn Lender>) -> Self {
        let values = lender.values();
        let (ptr, len) = (values.as_ptr(), values.len());
        Floats {
            repr: Repr::Lent { lender, ptr, len },
        }
    }

    /// The values at `range` of these, sharing the memory (no copy when lent, a copy of the range
    /// when owned).
    ///
    /// # Panics
    /// When `range` is out of bounds, as slicing does.
    pub fn part(&self, range: Range<usize>) -> Self {
        match &self.repr {
            Repr::Owned(v) => Floats::from(v[range].to_vec()),
            Repr::Lent { lender, ptr, len } => {
                assert!(
                    range.start <= range.end && range.end <= *len,
                    "range {range:?} out of {len} values"
                );
                Floats {
                    repr: Repr::Lent {
                        lender: lender.clone(),
                        // SAFETY: within the lent values, checked above.
                        ptr: unsafe { ptr.add(range.start) },
                        len: range.len(),
                    },
                }
            }
        }
    }

    /// These values with clones that share them: owned values move behind a reference count,
    /// so that a caller that hands the same geometry to many runs (each consumes a clone) copies
    /// nothing.
    pub fn into_shared(self) -> Self {
        match self.repr {
            Repr::Owned(v) => Floats::lent(Arc::new(Frozen(v))),
            Repr::Lent { .. } => self,
        }
    }

    /// True when the values are another owner's memory (no copy was made).
    pub fn is_lent(&self) -> bool {
        matches!(self.repr, Repr::Lent { .. })
    }

    /// The values as an owned vector (a copy only when lent).
    pub fn into_vec(self) -> Vec<f32> {
        match self.repr {
            Repr::Owned(v) => v,
            Repr::Lent { .. } => self.to_vec(),
        }
    }
}

/// Values that no one changes again.
struct Frozen(Vec<f32>);

// SAFETY: the vector is private to this module and never changed after construction.
unsafe impl Lender for Frozen {
    fn values(&self) -> &[f32] {
        &self.0
    }
}

impl From<Vec<f32>> for Floats {
    fn from(v: Vec<f32>) -> Self {
        Floats {
            repr: Repr::Owned(v),
        }
    }
}

impl Default for Floats {
    fn default() -> Self {
        Floats::from(Vec::new())
    }
}

impl Deref for Floats {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        match &self.repr {
            Repr::Owned(v) => v,
            // SAFETY: `ptr..ptr + len` lies within the lender's values, which stay unchanged
            // and alive while `lender` is held (the `Lender` contract).
            Repr::Lent { ptr, len, .. } => unsafe { std::slice::from_raw_parts(*ptr, *len) },
        }
    }
}

impl DerefMut for Floats {
    /// Copies lent values into an owned buffer first, so the lender's memory is never written.
    fn deref_mut(&mut self) -> &mut [f32] {
        if self.is_lent() {
            self.repr = Repr::Owned(self.to_vec());
        }
        match &mut self.repr {
            Repr::Owned(v) => v,
            Repr::Lent { .. } => unreachable!("made owned above"),
        }
    }
}

impl PartialEq for Floats {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl fmt::Debug for Floats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Floats")
            .field("len", &self.len())
            .field("lent", &self.is_lent())
            .finish()
    }
}

impl<'a> IntoIterator for &'a Floats {
    type Item = &'a f32;
    type IntoIter = std::slice::Iter<'a, f32>;

    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl<'a> IntoIterator for &'a mut Floats {
    type Item = &'a mut f32;
    type IntoIter = std::slice::IterMut<'a, f32>;

    /// Copies lent values first, as [`DerefMut`] does.
    fn into_iter(self) -> Self::IntoIter {
        self.iter_mut()
    }
}

impl FromIterator<f32> for Floats {
    fn from_iter<I: IntoIterator<Item = f32>>(iter: I) -> Self {
        Floats::from(iter.into_iter().collect::<Vec<f32>>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lender that owns its values, as a NumPy array does.
    struct Held(Vec<f32>);

    // SAFETY: the vector is never changed after construction.
    unsafe impl Lender for Held {
        fn values(&self) -> &[f32] {
            &self.0
        }
    }

    #[test]
    fn shared_values_are_cloned_without_a_copy() {
        let shared = Floats::from(vec![1.0, 2.0]).into_shared();
        let clone = shared.clone();
        assert!(clone.is_lent());
        assert_eq!(clone.as_ptr(), shared.as_ptr());
        assert_eq!(clone, Floats::from(vec![1.0, 2.0]));
    }

    #[test]
    fn lent_values_are_read_in_place_and_copied_only_on_write() {
        let held = Arc::new(Held(vec![1.0, 2.0, 3.0, 4.0]));
        let lent = Floats::lent(held.clone());
        assert!(lent.is_lent());
        assert_eq!(lent.as_ptr(), held.0.as_ptr(), "no copy on reading");
        let part = lent.part(1..3);
        assert_eq!(&*part, &[2.0, 3.0]);
        assert_eq!(
            part.as_ptr(),
            held.0[1..].as_ptr(),
            "a part shares the memory"
        );
        let mut written = part.clone();
        written[0] = 9.0;
        assert!(!written.is_lent());
        assert_eq!(&*written, &[9.0, 3.0]);
        assert_eq!(
            held.0,
            vec![1.0, 2.0, 3.0, 4.0],
            "the lender is never written"
        );
        assert_eq!(&*part, &[2.0, 3.0]);
        assert_eq!(part.into_vec(), vec![2.0, 3.0]);
    }

    #[test]
    fn owned_values_compare_equal_to_lent_ones() {
        let lent = Floats::lent(Arc::new(Held(vec![0.5, -1.0])));
        assert_eq!(lent, Floats::from(vec![0.5, -1.0]));
        assert_ne!(lent, Floats::from(vec![0.5, 1.0]));
        assert_eq!(
            Floats::from(vec![1.0, 2.0, 3.0]).part(1..2).into_vec(),
            vec![2.0]
        );
    }

    #[test]
    #[should_panic(expected = "out of 2 values")]
    fn a_part_beyond_the_lent_values_panics_as_slicing_does() {
        let _ = Floats::lent(Arc::new(Held(vec![0.5, -1.0]))).part(1..3);
    }
}
