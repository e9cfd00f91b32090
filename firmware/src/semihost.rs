//! ARM semihosting (ARM IHI 0069): what the board asks of the host it is emulated on. The
//! firmware uses it for three things only: its boot arguments (`SYS_GET_CMDLINE`), reading
//! provisioned files and captured frames (`SYS_OPEN`, `SYS_READ`, `SYS_CLOSE`: the camera's DMA
//! stand-in, see `device_wire`), and the panic log (`SYS_WRITE0`). QEMU serves these with
//! `-semihosting-config enable=on,target=native`.

use cortex_m_semihosting::nr;

/// Longest host path passed to `open`, bytes (NUL excluded).
pub const MAX_PATH: usize = 128;

/// Why a semihosting call failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostError {
    /// The path is empty or longer than [`MAX_PATH`].
    BadPath,
    /// The host could not open the file.
    Open,
    /// The host read fewer bytes than asked for.
    ShortRead,
    /// The host has no command line for the board.
    NoCommandLine,
}

/// An open host file, closed when dropped.
pub struct HostFile {
    handle: usize,
}

impl HostFile {
    /// Opens `path` for reading in binary mode.
    pub fn open(path: &str) -> Result<Self, HostError> {
        let bytes = path.as_bytes();
        if bytes.is_empty() || bytes.len() > MAX_PATH {
            return Err(HostError::BadPath);
        }
        let mut name = [0u8; MAX_PATH + 1];
        name.get_mut(..bytes.len())
            .ok_or(HostError::BadPath)?
            .copy_from_slice(bytes);
        let block = [name.as_ptr() as usize, nr::open::R_BINARY, bytes.len()];
        // SAFETY: SYS_OPEN reads `block` (three words) and the NUL-terminated name it points
        // to, both alive on this stack frame for the call; it writes nothing of ours.
        let handle = unsafe { cortex_m_semihosting::syscall(nr::OPEN, &block) };
        if handle == usize::MAX {
            return Err(HostError::Open);
        }
        Ok(Self { handle })
    }

    /// Reads up to `buf.len()` bytes from the file's current position; returns how many.
    pub fn read(&mut self, buf: &mut [u8]) -> usize {
        let block = [self.handle, buf.as_mut_ptr() as usize, buf.len()];
        // SAFETY: SYS_READ writes at most `buf.len()` bytes into `buf`, which we borrow
        // mutably for the call; it returns the number of bytes it did not read.
        let not_read = unsafe { cortex_m_semihosting::syscall(nr::READ, &block) };
        buf.len().saturating_sub(not_read)
    }

    /// Fills `pixels` with the file's next `2 · pixels.len()` bytes, little-endian `u16`s (the
    /// board's own byte order, so the bytes go straight into the buffer: the DMA stand-in).
    pub fn read_pixels(&mut self, pixels: &mut [u16]) -> Result<(), HostError> {
        let len = core::mem::size_of_val(pixels);
        // SAFETY: the byte view covers exactly the memory of `pixels`, which is borrowed
        // mutably for its whole life; every bit pattern is a valid `u16`, and `u8` has no
        // alignment requirement.
        let bytes =
            unsafe { core::slice::from_raw_parts_mut(pixels.as_mut_ptr().cast::<u8>(), len) };
        if self.read(bytes) == len {
            Ok(())
        } else {
            Err(HostError::ShortRead)
        }
    }
}

impl Drop for HostFile {
    fn drop(&mut self) {
        let block = [self.handle];
        // SAFETY: SYS_CLOSE reads one word, the handle SYS_OPEN gave us, closed once here.
        let _ = unsafe { cortex_m_semihosting::syscall(nr::CLOSE, &block) };
    }
}

/// The bytes of `pixels` in memory order (little-endian on this board), for their CRC.
pub fn pixel_bytes(pixels: &[u16]) -> &[u8] {
    // SAFETY: a shared byte view of exactly the memory of `pixels`, living no longer than it;
    // `u8` has no alignment requirement and every `u16` byte is initialised.
    unsafe {
        core::slice::from_raw_parts(pixels.as_ptr().cast::<u8>(), core::mem::size_of_val(pixels))
    }
}

/// The board's command line (QEMU `-semihosting-config arg=...`) into `buf`; returns it.
pub fn command_line(buf: &mut [u8]) -> Result<&str, HostError> {
    let mut block = [buf.as_mut_ptr() as usize, buf.len()];
    // SAFETY: SYS_GET_CMDLINE writes at most `buf.len()` bytes (NUL included) into `buf` and
    // the length into `block[1]`; both are borrowed mutably for the call.
    // (The block goes as a pointer made from `&mut`: the host writes through it.)
    let status =
        unsafe { cortex_m_semihosting::syscall1(nr::GET_CMDLINE, block.as_mut_ptr() as usize) };
    if status != 0 {
        return Err(HostError::NoCommandLine);
    }
    let len = block[1].min(buf.len());
    let text = buf.get(..len).ok_or(HostError::NoCommandLine)?;
    // Some hosts count the terminating NUL in the length.
    let text = text.split(|&b| b == 0).next().unwrap_or_default();
    core::str::from_utf8(text).map_err(|_| HostError::NoCommandLine)
}

/// Writes `text` to the host's standard error (the board log). Never used for key material.
pub fn log(text: &str) {
    let mut line = [0u8; 256];
    let n = text.len().min(line.len() - 1);
    if let (Some(dst), Some(src)) = (line.get_mut(..n), text.as_bytes().get(..n)) {
        dst.copy_from_slice(src);
    }
    // SAFETY: SYS_WRITE0 reads the NUL-terminated string at the pointer, `line`, which is
    // NUL-terminated (n < len) and alive for the call.
    let _ = unsafe { cortex_m_semihosting::syscall1(nr::WRITE0, line.as_ptr() as usize) };
}
