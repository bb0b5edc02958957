//! Output files that are never left half-written, and never written over anything but a regular file.
//!
//! Every output goes through [`write_atomic`] (one file) or an [`OutputSet`] (several files, all or none):
//! the bytes go into a temporary file beside the target, are synced, and are renamed over it. Before that,
//! [`check_output_path`] resolves the target: a symlink is followed to the file it names (the link stays a
//! link, its target is replaced), and anything at the path that is not a regular file (a device, a FIFO, a
//! socket, a folder) is refused with an error that says what it is. Commands check all their output paths
//! with [`check_output_path`] before their work starts, so a bad path costs nothing.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Why an output path cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Something other than a regular file is at the path.
    #[error("{path}: is {what}, not a regular file: deltaloop only replaces regular files (give a file path)")]
    NotRegular {
        /// The path (after following symlinks).
        path: PathBuf,
        /// What is there: "a character device", "a FIFO", ...
        what: &'static str,
    },
    /// The path names no file (it ends in `..` or `/`).
    #[error("{path}: names no file")]
    NoFileName {
        /// The path.
        path: PathBuf,
    },
    /// The folder the file would go into does not exist or is not a folder.
    #[error("{path}: its folder {folder} does not exist (create it first)")]
    NoFolder {
        /// The path.
        path: PathBuf,
        /// Its folder.
        folder: PathBuf,
    },
    /// An I/O error while writing.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

impl From<OutputError> for std::io::Error {
    fn from(e: OutputError) -> std::io::Error {
        let kind = match &e {
            OutputError::Io { source, .. } => source.kind(),
            OutputError::NoFolder { .. } => std::io::ErrorKind::NotFound,
            _ => std::io::ErrorKind::InvalidInput,
        };
        std::io::Error::new(kind, e.to_string())
    }
}

fn describe(ft: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    if ft.is_dir() {
        "a folder"
    } else if ft.is_char_device() {
        "a character device"
    } else if ft.is_block_device() {
        "a block device"
    } else if ft.is_fifo() {
        "a FIFO"
    } else if ft.is_socket() {
        "a socket"
    } else {
        "not a file"
    }
}

/// Resolves an output path: follows symlinks to their target, refuses what is not a regular file (or
/// absent), and checks that the folder exists. Returns the path that will be replaced.
///
/// # Errors
/// [`OutputError::NotRegular`], [`OutputError::NoFileName`], [`OutputError::NoFolder`].
pub fn check_output_path(path: &Path) -> Result<PathBuf, OutputError> {
    // follow a chain of symlinks (a dangling link's target is created), at most 40 hops as the kernel does
    let mut target = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&target) {
            Ok(m) if m.file_type().is_symlink() => {
                let link = std::fs::read_link(&target).map_err(|source| OutputError::Io {
                    path: target.clone(),
                    source,
                })?;
                target = match target.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            Ok(m) if m.file_type().is_file() => break,
            Ok(m) => {
                return Err(OutputError::NotRegular {
                    path: target,
                    what: describe(m.file_type()),
                })
            }
            Err(_) => break,
        }
    }
    if target.file_name().is_none() {
        return Err(OutputError::NoFileName { path: target });
    }
    let folder = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !folder.is_dir() {
        return Err(OutputError::NoFolder {
            path: target,
            folder,
        });
    }
    Ok(target)
}

fn temporary_beside(target: &Path, n: usize) -> PathBuf {
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(target.file_name().unwrap_or_default());
    tmp_name.push(format!(".tmp-{}-{n}", std::process::id()));
    target.with_file_name(tmp_name)
}

fn write_temporary(tmp: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(tmp)?;
    f.write_all(bytes)?;
    f.sync_all()
}

/// Several output files written all or none: [`OutputSet::add`] writes each into its temporary,
/// [`OutputSet::commit`] renames them all over their targets. Dropped without a commit (an error on the
/// way), it removes its temporaries and leaves every earlier file as it was.
#[derive(Debug, Default)]
pub struct OutputSet {
    staged: Vec<(PathBuf, PathBuf)>,
}

impl OutputSet {
    /// An empty set.
    pub fn new() -> OutputSet {
        OutputSet::default()
    }

    /// Writes `bytes` into a temporary beside `path` (checked with [`check_output_path`]).
    ///
    /// # Errors
    /// The path's [`OutputError`], or the I/O error of the temporary.
    pub fn add(&mut self, path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
        let target = check_output_path(path)?;
        let tmp = temporary_beside(&target, self.staged.len());
        if let Err(source) = write_temporary(&tmp, bytes) {
            let _ = std::fs::remove_file(&tmp);
            return Err(OutputError::Io {
                path: path.to_path_buf(),
                source,
            });
        }
        self.staged.push((tmp, target));
        Ok(())
    }

    /// Streams an output into a temporary beside `path` (checked with [`check_output_path`]): `write` gets
    /// a buffered writer on it, so memory stays flat in the output's length.
    ///
    /// # Errors
    /// The path's [`OutputError`], the I/O error of the temporary, or `write`'s own error; on any of them
    /// the temporary is removed.
    pub fn add_streamed<E: From<OutputError>>(
        &mut self,
        path: &Path,
        write: impl FnOnce(&mut dyn std::io::Write) -> Result<(), E>,
    ) -> Result<(), E> {
        let target = check_output_path(path)?;
        let tmp = temporary_beside(&target, self.staged.len());
        let io = |source| OutputError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(io)?;
        // staged at once, so that an error below removes the temporary (Drop)
        self.staged.push((tmp, target));
        let mut w = std::io::BufWriter::with_capacity(1 << 16, file);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        Ok(())
    }

    /// Renames every temporary over its target.
    ///
    /// # Errors
    /// The first rename that fails (the rest are removed; renames within a folder fail only if the folder
    /// changed under the run).
    pub fn commit(mut self) -> Result<(), OutputError> {
        let staged = std::mem::take(&mut self.staged);
        let mut result = Ok(());
        for (tmp, target) in staged {
            if result.is_ok() {
                if let Err(source) = std::fs::rename(&tmp, &target) {
                    result = Err(OutputError::Io {
                        path: target,
                        source,
                    });
                }
            }
            let _ = std::fs::remove_file(&tmp);
        }
        result
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        for (tmp, _) in &self.staged {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically: into a temporary file beside it, synced, then renamed over it. A
/// symlink is written through to its target; anything but a regular file at the path is refused. A failure
/// leaves any earlier file at `path` as it was and removes the temporary.
///
/// # Errors
/// The [`OutputError`] (as an I/O error), with the path in its message.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut set = OutputSet::new();
    set.add(path, bytes)?;
    Ok(set.commit()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("deltaloop-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn replaces_the_whole_file_and_leaves_no_temporary() {
        let dir = scratch("whole");
        let p = dir.join("a.txt");
        write_atomic(&p, b"first, longer content").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert_eq!(names(&dir), ["a.txt"]);
        // a failing write (into a missing folder) reports the path and touches nothing else
        let e = write_atomic(&dir.join("missing/b.txt"), b"x").unwrap_err();
        assert!(e.to_string().contains("missing"), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_device_a_fifo_or_a_folder_is_refused_and_left_as_it_was() {
        use std::os::unix::fs::FileTypeExt as _;
        let e = write_atomic(Path::new("/dev/null"), b"x").unwrap_err();
        assert!(e.to_string().contains("a character device"), "{e}");
        assert!(std::fs::metadata("/dev/null")
            .unwrap()
            .file_type()
            .is_char_device());
        let dir = scratch("fifo");
        let fifo = dir.join("f");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: `c` is a valid NUL-terminated path; mkfifo only creates a file system entry.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = write_atomic(&fifo, b"x").unwrap_err();
        assert!(e.to_string().contains("a FIFO"), "{e}");
        assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());
        let e = write_atomic(&dir, b"x").unwrap_err();
        assert!(e.to_string().contains("a folder"), "{e}");
        assert_eq!(names(&dir), ["f"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_symlink_is_written_through_to_its_target_and_stays_a_link() {
        let dir = scratch("link");
        let target = dir.join("target.csv");
        std::fs::write(&target, b"old").unwrap();
        let link = dir.join("link.csv");
        std::os::unix::fs::symlink("target.csv", &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        // a link to a device is refused like the device
        let dev = dir.join("dev");
        std::os::unix::fs::symlink("/dev/null", &dev).unwrap();
        let e = write_atomic(&dev, b"x").unwrap_err();
        assert!(e.to_string().contains("/dev/null"), "{e}");
        assert_eq!(names(&dir), ["dev", "link.csv", "target.csv"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_set_writes_all_or_none() {
        let dir = scratch("set");
        std::fs::write(dir.join("a"), b"old a").unwrap();
        {
            let mut set = OutputSet::new();
            set.add(&dir.join("a"), b"new a").unwrap();
            // the second output is refused: the set is dropped, the first file keeps its old content
            assert!(set.add(Path::new("/dev/null"), b"x").is_err());
        }
        assert_eq!(std::fs::read(dir.join("a")).unwrap(), b"old a");
        assert_eq!(names(&dir), ["a"]);
        let mut set = OutputSet::new();
        set.add(&dir.join("a"), b"new a").unwrap();
        set.add(&dir.join("b"), b"new b").unwrap();
        assert_eq!(std::fs::read(dir.join("a")).unwrap(), b"old a");
        set.commit().unwrap();
        assert_eq!(std::fs::read(dir.join("a")).unwrap(), b"new a");
        assert_eq!(std::fs::read(dir.join("b")).unwrap(), b"new b");
        assert_eq!(names(&dir), ["a", "b"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
