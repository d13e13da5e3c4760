//! Fixed-capacity containers that live inline in `#[repr(C)]` messages.
//!
//! Shared memory needs a fixed size, but JSON/CBOR on Zenoh should carry only the
//! used part; so these serialize as a plain sequence / string and refuse to
//! deserialize more than the capacity (a clear error, not a truncation).
use iceoryx2::prelude::ZeroCopySend;
use serde::de::{Error as _, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;

/// Up to `N` items of `T`, with the count stored beside them.
#[derive(Clone, Copy)]
#[repr(C)]
pub struct FixedVec<T: Copy + Default, const N: usize> {
    len: u32,
    items: [T; N],
}

// SAFETY: plain data: a u32 and an array of ZeroCopySend values, no pointers.
unsafe impl<T: Copy + Default + ZeroCopySend, const N: usize> ZeroCopySend for FixedVec<T, N> {}

/// Error for pushing or decoding past the capacity.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("capacity exceeded: {len} items given, at most {cap} fit")]
pub struct CapacityError {
    pub len: usize,
    pub cap: usize,
}

impl<T: Copy + Default, const N: usize> FixedVec<T, N> {
    pub const CAPACITY: usize = N;

    pub fn new() -> Self {
        Self {
            len: 0,
            items: [T::default(); N],
        }
    }

    pub fn from_slice(s: &[T]) -> Result<Self, CapacityError> {
        let mut v = Self::new();
        v.extend_from_slice(s)?;
        Ok(v)
    }

    pub fn push(&mut self, x: T) -> Result<(), CapacityError> {
        let n = self.len();
        if n >= N {
            return Err(CapacityError { len: n + 1, cap: N });
        }
        self.items[n] = x;
        self.len += 1;
        Ok(())
    }

    pub fn extend_from_slice(&mut self, s: &[T]) -> Result<(), CapacityError> {
        let n = self.len();
        if n + s.len() > N {
            return Err(CapacityError {
                len: n + s.len(),
                cap: N,
            });
        }
        self.items[n..n + s.len()].copy_from_slice(s);
        self.len += s.len() as u32;
        Ok(())
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Number of valid items. A corrupt length (from a misbehaving peer writing
    /// shared memory) is clamped so slicing never panics.
    pub fn len(&self) -> usize {
        (self.len as usize).min(N)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn is_full(&self) -> bool {
        self.len() == N
    }

    pub fn as_slice(&self) -> &[T] {
        &self.items[..self.len()]
    }

    /// True when the stored length is within capacity (see [`len`](Self::len)).
    pub fn is_valid(&self) -> bool {
        self.len as usize <= N
    }
}

impl<T: Copy + Default, const N: usize> Default for FixedVec<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Copy + Default + PartialEq, const N: usize> PartialEq for FixedVec<T, N> {
    fn eq(&self, o: &Self) -> bool {
        self.as_slice() == o.as_slice()
    }
}

impl<T: Copy + Default + fmt::Debug, const N: usize> fmt::Debug for FixedVec<T, N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.as_slice()).finish()
    }
}

impl<T: Copy + Default + Serialize, const N: usize> Serialize for FixedVec<T, N> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.as_slice().serialize(s)
    }
}

impl<'de, T: Copy + Default + Deserialize<'de>, const N: usize> Deserialize<'de>
    for FixedVec<T, N>
{
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T, const N: usize>(std::marker::PhantomData<T>);
        impl<'de, T: Copy + Default + Deserialize<'de>, const N: usize> Visitor<'de> for V<T, N> {
            type Value = FixedVec<T, N>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "a sequence of at most {N} items")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<Self::Value, A::Error> {
                let mut v = FixedVec::new();
                while let Some(x) = a.next_element()? {
                    v.push(x).map_err(A::Error::custom)?;
                }
                Ok(v)
            }
        }
        d.deserialize_seq(V::<T, N>(std::marker::PhantomData))
    }
}

/// UTF-8 text of at most `N` bytes, inline.
#[derive(Clone, Copy)]
#[repr(C)]
pub struct FixedStr<const N: usize> {
    bytes: FixedVec<u8, N>,
}

// SAFETY: plain bytes.
unsafe impl<const N: usize> ZeroCopySend for FixedStr<N> {}

impl<const N: usize> FixedStr<N> {
    pub fn new() -> Self {
        Self {
            bytes: FixedVec::new(),
        }
    }

    /// Copies `s`, cutting it at a char boundary if it is longer than `N` bytes
    /// (status details and error texts are informative; losing the tail is fine).
    pub fn truncated(s: &str) -> Self {
        let mut end = s.len().min(N);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        let mut v = Self::new();
        let _ = v.bytes.extend_from_slice(&s.as_bytes()[..end]);
        v
    }

    /// Copies `s`, or fails if it does not fit.
    pub fn try_from_str(s: &str) -> Result<Self, CapacityError> {
        Ok(Self {
            bytes: FixedVec::from_slice(s.as_bytes())?,
        })
    }

    /// Replaces the text with `s`, or fails (unchanged length 0) if it does not fit.
    /// Writes only `s.len()` bytes: for building a message in place.
    pub fn set(&mut self, s: &str) -> Result<(), CapacityError> {
        self.bytes.clear();
        self.bytes.extend_from_slice(s.as_bytes())
    }

    /// Bytes in use (the text's length).
    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// The text; invalid UTF-8 written by a foreign peer shows as U+FFFD instead of failing.
    pub fn as_str(&self) -> std::borrow::Cow<'_, str> {
        String::from_utf8_lossy(self.bytes.as_slice())
    }
}

impl<const N: usize> Default for FixedStr<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> PartialEq for FixedStr<N> {
    fn eq(&self, o: &Self) -> bool {
        self.bytes == o.bytes
    }
}

impl<const N: usize> fmt::Debug for FixedStr<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(&*self.as_str(), f)
    }
}

impl<const N: usize> Serialize for FixedStr<N> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.as_str())
    }
}

impl<'de, const N: usize> Deserialize<'de> for FixedStr<N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        FixedStr::try_from_str(&s).map_err(D::Error::custom)
    }
}
