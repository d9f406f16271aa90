//! The optional object-store directory for large artefacts (model weights
//! and training checkpoints above [`super::StoreOptions::blob_inline_max`]
//! bytes): each is a file named by its sha256, `DIR/ab/abcdef…`, written
//! before the row that names it commits, so a row never names a file that
//! is not there. The database keeps the sha256 and the size and stays the
//! truth: a file whose bytes do not hash to the row's sha256 is reported as
//! corrupt, never served.
//!
//! Several servers sharing a PostgreSQL database share the directory too
//! (a network file system): names are content hashes, so two servers
//! writing the same artefact write the same bytes.

use super::{Result, StoreError, sha256_hex};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A directory of content-addressed files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BlobDir {
    root: PathBuf,
}

fn io_error(what: &str, path: &Path, e: std::io::Error) -> StoreError {
    StoreError::Blob(format!("{what} {}: {e}", path.display()))
}

impl BlobDir {
    /// The directory `root`, created when missing.
    pub fn open(root: &Path) -> Result<BlobDir> {
        std::fs::create_dir_all(root).map_err(|e| io_error("creating the blob directory", root, e))?;
        Ok(BlobDir {
            root: root.to_path_buf(),
        })
    }

    /// Where the artefact of hash `sha` lives.
    pub fn path_of(&self, sha: &str) -> PathBuf {
        let prefix = sha.get(..2).unwrap_or("00");
        self.root.join(prefix).join(sha)
    }

    /// Stores `bytes` under their sha256 (returned), durably: written to a
    /// temporary file, synced, then renamed into place. An artefact already
    /// there with the same hash is kept.
    pub fn put(&self, bytes: &[u8]) -> Result<String> {
        let sha = sha256_hex(bytes);
        let path = self.path_of(&sha);
        if self.read_checked(&sha, bytes.len() as u64).is_ok() {
            return Ok(sha);
        }
        let dir = path.parent().unwrap_or(&self.root);
        std::fs::create_dir_all(dir).map_err(|e| io_error("creating", dir, e))?;
        let tmp = dir.join(format!(".{sha}.{}.tmp", uuid::Uuid::now_v7()));
        let write = || -> std::io::Result<()> {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(bytes)?;
            f.sync_all()?;
            std::fs::rename(&tmp, &path)?;
            // The rename itself survives a crash once the directory is synced.
            std::fs::File::open(dir)?.sync_all()
        };
        write().map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            io_error("writing", &path, e)
        })?;
        Ok(sha)
    }

    /// The artefact of hash `sha` and `size` bytes, checked against both.
    pub fn read_checked(&self, sha: &str, size: u64) -> Result<Vec<u8>> {
        let path = self.path_of(sha);
        let bytes = std::fs::read(&path).map_err(|e| io_error("reading", &path, e))?;
        let got = sha256_hex(&bytes);
        if bytes.len() as u64 != size || got != sha {
            return Err(StoreError::Corrupt {
                what: "artefact",
                message: format!(
                    "{} holds {} bytes hashing to {got}, but the database records {size} bytes with sha256 {sha}",
                    path.display(),
                    bytes.len()
                ),
            });
        }
        Ok(bytes)
    }

    /// Removes the artefact of hash `sha` (nothing when absent).
    pub fn remove(&self, sha: &str) {
        let path = self.path_of(sha);
        if let Err(e) = std::fs::remove_file(&path)
            && e.kind() != std::io::ErrorKind::NotFound
        {
            tracing::warn!(path = %path.display(), error = %e, "removing an unreferenced artefact");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_artefact_is_named_by_its_hash_and_checked_when_read() {
        let dir = tempfile::tempdir().unwrap();
        let blobs = BlobDir::open(&dir.path().join("blobs")).unwrap();
        let sha = blobs.put(b"weights").unwrap();
        assert_eq!(sha, sha256_hex(b"weights"));
        assert!(
            blobs
                .path_of(&sha)
                .starts_with(dir.path().join("blobs").join(&sha[..2]))
        );
        assert_eq!(blobs.read_checked(&sha, 7).unwrap(), b"weights");
        // Again: the same file, no temporary left behind.
        assert_eq!(blobs.put(b"weights").unwrap(), sha);
        let files: Vec<_> = std::fs::read_dir(blobs.path_of(&sha).parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(files, [std::ffi::OsString::from(&sha)]);
        // A changed file is corrupt, and says where and why.
        std::fs::write(blobs.path_of(&sha), b"weightz").unwrap();
        let e = blobs.read_checked(&sha, 7).unwrap_err().to_string();
        assert!(e.contains(&sha) && e.contains("hashing to"), "{e}");
        // put repairs it.
        blobs.put(b"weights").unwrap();
        assert_eq!(blobs.read_checked(&sha, 7).unwrap(), b"weights");
        blobs.remove(&sha);
        let e = blobs.read_checked(&sha, 7).unwrap_err().to_string();
        assert!(e.starts_with("blob store: reading"), "{e}");
    }
}
