//! A file in shared memory (tmpfs, `/dev/shm`), mapped read-write and shared:
//! the sleepers board, the direct lanes and the bench's spin floor live in
//! such files.
use std::os::fd::AsRawFd;
use std::path::Path;

/// The mapping of a shared-memory file's first `len` bytes; unmapped on drop.
/// What lies in it, and who may touch which bytes when, is its user's
/// business: every user here accesses it through atomics or under a
/// protocol of its own (each says which).
pub struct SharedFile {
    ptr: *mut u8,
    len: usize,
}

// SAFETY: the mapping is valid in every thread of the process; concurrent
// access to its bytes is governed by the users (see the type's docs).
unsafe impl Send for SharedFile {}
// SAFETY: as above.
unsafe impl Sync for SharedFile {}

impl SharedFile {
    /// Opens `path`, creating it if `create` (else it must exist), extends it
    /// to at least `len` bytes and maps them. Racing creators extend to the same
    /// length; new bytes read as zero. The error names the step and the file.
    pub fn open(path: &Path, len: usize, create: bool) -> std::io::Result<Self> {
        let named = |what: &str, e: std::io::Error| {
            std::io::Error::new(e.kind(), format!("{what} {}: {e}", path.display()))
        };
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(create)
            .truncate(false)
            .open(path)
            .map_err(|e| named("opening", e))?;
        if f.metadata().map_err(|e| named("stat of", e))?.len() < len as u64 {
            f.set_len(len as u64).map_err(|e| named("sizing", e))?;
        }
        // SAFETY: maps len bytes of a regular file of at least len bytes, shared;
        // the mapping outlives the descriptor (POSIX) and is unmapped in Drop.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                f.as_raw_fd(),
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(named("mapping", std::io::Error::last_os_error()));
        }
        Ok(Self { ptr: p.cast(), len })
    }

    /// The first byte (page-aligned).
    pub fn ptr(&self) -> *mut u8 {
        self.ptr
    }

    /// Bytes mapped.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Never true (a mapping has at least one byte); for clippy's `len` rule.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl Drop for SharedFile {
    fn drop(&mut self) {
        // SAFETY: unmaps exactly the mapping created in open.
        unsafe { libc::munmap(self.ptr.cast(), self.len) };
    }
}
