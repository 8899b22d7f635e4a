//! A heap-backed simulated NOR flash for the host rig, optionally saved to a file between runs
//! (the unit's flash survives a power cycle; so does this image).

use embedded_storage::nor_flash::{ErrorType, NorFlash, NorFlashError, NorFlashErrorKind, ReadNorFlash};
use std::path::Path;

/// Erase sector size.
pub const SECTOR: usize = 4096;

/// A NOR flash in a `Vec`: 1-byte reads, 4-byte writes that AND bits, 4 KiB sector erase.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VecFlash {
    bytes: Vec<u8>,
}

/// Flash access errors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlashError {
    /// Outside the device.
    OutOfBounds,
    /// Not aligned to the write or erase size.
    NotAligned,
}

impl NorFlashError for FlashError {
    fn kind(&self) -> NorFlashErrorKind {
        match self {
            FlashError::OutOfBounds => NorFlashErrorKind::OutOfBounds,
            FlashError::NotAligned => NorFlashErrorKind::NotAligned,
        }
    }
}

impl VecFlash {
    /// An erased flash of `size` bytes (rounded up to whole sectors).
    pub fn new(size: usize) -> Self {
        VecFlash {
            bytes: vec![0xFF; size.div_ceil(SECTOR) * SECTOR],
        }
    }

    /// Loads an image saved with [`VecFlash::save`], or a new erased one of `size` if the file does
    /// not exist.
    pub fn load_or_new(path: &Path, size: usize) -> std::io::Result<Self> {
        match std::fs::read(path) {
            Ok(b) if b.len() % SECTOR == 0 && !b.is_empty() => Ok(VecFlash { bytes: b }),
            Ok(_) => Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{}: not a flash image", path.display()),
            )),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::new(size)),
            Err(e) => Err(e),
        }
    }

    /// Saves the image (through a temporary file and a rename).
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, &self.bytes)?;
        std::fs::rename(tmp, path)
    }

    /// The raw bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The raw bytes, for power-cut experiments.
    pub fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.bytes
    }

    fn range(&self, offset: u32, len: usize) -> Result<std::ops::Range<usize>, FlashError> {
        let start = offset as usize;
        let end = start.checked_add(len).ok_or(FlashError::OutOfBounds)?;
        if end > self.bytes.len() {
            return Err(FlashError::OutOfBounds);
        }
        Ok(start..end)
    }
}

impl ErrorType for VecFlash {
    type Error = FlashError;
}

impl ReadNorFlash for VecFlash {
    const READ_SIZE: usize = 1;
    fn read(&mut self, offset: u32, bytes: &mut [u8]) -> Result<(), FlashError> {
        let r = self.range(offset, bytes.len())?;
        bytes.copy_from_slice(&self.bytes[r]);
        Ok(())
    }
    fn capacity(&self) -> usize {
        self.bytes.len()
    }
}

impl NorFlash for VecFlash {
    const WRITE_SIZE: usize = 4;
    const ERASE_SIZE: usize = SECTOR;
    fn erase(&mut self, from: u32, to: u32) -> Result<(), FlashError> {
        if !(from as usize).is_multiple_of(SECTOR) || !(to as usize).is_multiple_of(SECTOR) || to < from {
            return Err(FlashError::NotAligned);
        }
        let r = self.range(from, (to - from) as usize)?;
        self.bytes[r].fill(0xFF);
        Ok(())
    }
    fn write(&mut self, offset: u32, bytes: &[u8]) -> Result<(), FlashError> {
        if !(offset as usize).is_multiple_of(4) || !bytes.len().is_multiple_of(4) {
            return Err(FlashError::NotAligned);
        }
        let r = self.range(offset, bytes.len())?;
        for (d, s) in self.bytes[r].iter_mut().zip(bytes) {
            *d &= *s;
        }
        Ok(())
    }
}
