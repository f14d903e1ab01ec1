//! A flash image read from disk into memory the core can read in place.

use std::path::Path;

use dpvo_core::FlashImage;

use crate::cli_error::{CliError, CliResult};

/// The bytes of a flash-image file at an 8-byte aligned address: the core
/// reads f16 tensors zero-copy and refuses an image whose start is not
/// 2-byte aligned, which a plain `Vec<u8>` does not promise.
#[derive(Debug)]
pub struct FlashBytes {
    words: Vec<u64>,
    len: usize,
}

impl FlashBytes {
    /// Reads `path`; exit-2 error naming it when it cannot be read.
    pub fn read(path: &Path) -> CliResult<FlashBytes> {
        let bytes = std::fs::read(path).map_err(|e| CliError::input(path, format!("cannot read flash image: {e}")))?;
        Ok(FlashBytes::copy_of(&bytes))
    }

    /// An aligned copy of image bytes held elsewhere (an image changed in memory, say).
    pub fn copy_of(bytes: &[u8]) -> FlashBytes {
        let mut words = vec![0u64; bytes.len().div_ceil(8)];
        bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        FlashBytes { words, len: bytes.len() }
    }

    /// The file's bytes.
    pub fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u64, u8>(&self.words)[..self.len]
    }

    /// The core's checked view of the bytes; exit-2 error naming `path`, the
    /// file they were read from, when the core refuses them.
    pub fn image(&self, path: &Path) -> CliResult<FlashImage<'_>> {
        FlashImage::new_checked(self.bytes()).map_err(|e| CliError::input(path, format!("flash image refused: {e}")))
    }

    /// The file's length in bytes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the file is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_round_trip_aligned() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.dpvo");
        std::fs::write(&p, [1u8, 2, 3, 4, 5]).unwrap();
        let f = FlashBytes::read(&p).unwrap();
        assert_eq!(f.bytes(), &[1, 2, 3, 4, 5]);
        assert_eq!(f.bytes().as_ptr() as usize % 8, 0);
        assert_eq!(f.len(), 5);
        let err = f.image(&p).unwrap_err().to_string();
        assert!(err.contains("x.dpvo") && err.contains("flash image refused"), "{err}");
        let c = FlashBytes::copy_of(&[9, 8, 7]);
        assert_eq!((c.bytes(), c.bytes().as_ptr() as usize % 8), (&[9u8, 8, 7][..], 0));
        let err = FlashBytes::read(&dir.path().join("missing")).unwrap_err();
        assert_eq!(err.exit_code(), 2);
    }
}
