//! Output files that are never left half-written, and never written over anything but a regular file.
//!
//! Every output goes through [`write_atomic`] (one file) or an [`OutputSet`] (several files, all or none):
//! the bytes go into a temporary file beside the target, are synced, and are renamed over it. Before that,
//! [`check_output_path`] resolves the target: a symlink is followed to the file it names (the link stays a
//! link, its target is replaced), and anything at the path that is not a regular file (a device, a FIFO, a
//! socket, a folder) is refused with an error that says what it is, as is a chain of more than 40 links (a
//! loop). Commands check all their output paths with [`check_output_paths`] before their work starts, so a
//! bad path costs nothing, and two outputs on one file (however spelled) are refused there and again by
//! the [`OutputSet`], so that one never silently replaces the other.
//!
//! A folder a command writes a set of files into (`--out DIR`) is created and locked by
//! [`OutputSet::lock_folder`], the one way to get one: an exclusive `flock` on the folder itself (no lock
//! file is added to it), held by the set until its files are renamed in or it is dropped. Two deltaloops
//! writing one folder at once would otherwise interleave their renames and leave a mixed set (one run's
//! report.json beside the other's trace.csv); the second is refused at once instead, with the folder's
//! name, and the first one's set is left whole.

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
    /// The path is a chain of more symlinks than the kernel follows (a loop, or a chain of over 40).
    #[error("{path}: more than {MAX_SYMLINK_HOPS} levels of symlinks (a loop?): give the file's own path")]
    TooManyLinks {
        /// The path as given.
        path: PathBuf,
    },
    /// Two outputs of one command resolve to the same file: one would silently replace the other.
    #[error("{second_flag} {second}: the same file as {first_flag} {first}: give each output a file of its own")]
    SameFile {
        /// The flag of the output named first.
        first_flag: String,
        /// Its path.
        first: PathBuf,
        /// The flag of the one named second.
        second_flag: String,
        /// Its path.
        second: PathBuf,
    },
    /// An output resolves to a file the same command reads: writing it would destroy the input.
    #[error("{flag} {path}: the same file as the input {}: an output never replaces an input (give another file)", flag_and_path(input_flag, input))]
    OverInput {
        /// The output's flag.
        flag: String,
        /// Its path.
        path: PathBuf,
        /// The input's flag.
        input_flag: String,
        /// The input's path.
        input: PathBuf,
    },
    /// One [`OutputSet`] asked to write the same file twice.
    #[error("{path}: written twice by one command (two of its outputs name the same file)")]
    Twice {
        /// The file (after following symlinks).
        path: PathBuf,
    },
    /// Another deltaloop holds the lock of the output folder ([`OutputSet::lock_folder`]): it is writing
    /// its own set of files there.
    #[error("{flag} {}: another deltaloop holds this folder's lock (it is writing its files there): wait for it to end, or give another folder", folder.display())]
    Locked {
        /// The flag that named the folder.
        flag: String,
        /// The folder as given.
        folder: PathBuf,
    },
    /// An I/O error while writing. The message holds the error (it is not also given as the source,
    /// which the error chain would print a second time).
    #[error("{path}: {error}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        error: std::io::Error,
    },
    /// One output of a command refused ([`check_output_paths`]): the flag that named it, with why as
    /// the source (the chain prints `--trace`, then the path's error).
    #[error("{flag}")]
    Flag {
        /// The flag that named the output.
        flag: String,
        /// Why its path cannot be written.
        #[source]
        source: Box<OutputError>,
    },
    /// The output folder's path is something other than a folder ([`OutputSet::lock_folder`]).
    #[error("{flag} {}: is {what}, not a folder (give a folder; it is created if missing)", folder.display())]
    NotFolder {
        /// The flag that named the folder.
        flag: String,
        /// The folder as given.
        folder: PathBuf,
        /// What is there: "a regular file", "a FIFO", ...
        what: &'static str,
    },
    /// The output folder cannot be created ([`OutputSet::lock_folder`]).
    #[error("{flag}: creating the output folder {}: {error}", folder.display())]
    CreateFolder {
        /// The flag that named the folder.
        flag: String,
        /// The folder as given.
        folder: PathBuf,
        /// Why (shown in the message, not given as the source).
        error: std::io::Error,
    },
    /// The output folder cannot be opened or locked for a reason other than another deltaloop holding
    /// it ([`OutputSet::lock_folder`]).
    #[error("{flag} {}: cannot lock the folder against another deltaloop writing into it: {error}", folder.display())]
    CannotLock {
        /// The flag that named the folder.
        flag: String,
        /// The folder as given.
        folder: PathBuf,
        /// Why (shown in the message, not given as the source).
        error: std::io::Error,
    },
}

impl OutputError {
    /// This error under the flag that named the output ([`OutputError::Flag`]): the chain prints the
    /// flag, then this error.
    pub fn under(self, flag: &str) -> OutputError {
        OutputError::Flag {
            flag: flag.to_string(),
            source: Box::new(self),
        }
    }
}

impl From<OutputError> for std::io::Error {
    fn from(e: OutputError) -> std::io::Error {
        let kind = match &e {
            OutputError::Io { error, .. } => error.kind(),
            OutputError::NoFolder { .. } => std::io::ErrorKind::NotFound,
            _ => std::io::ErrorKind::InvalidInput,
        };
        std::io::Error::new(kind, e.to_string())
    }
}

/// What a file that is not a regular file is, in words ("a folder", "a FIFO", "a character device"...), for
/// the errors of outputs and inputs ([`crate::input`]) alike.
pub fn file_kind(ft: std::fs::FileType) -> &'static str {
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

/// The most symlinks [`check_output_path`] follows in a chain, as the kernel (`ELOOP` past 40).
pub const MAX_SYMLINK_HOPS: usize = 40;

/// Resolves an output path: follows symlinks to their target, refuses what is not a regular file (or
/// absent), and checks that the folder exists. Returns the path that will be replaced.
///
/// # Errors
/// [`OutputError::NotRegular`], [`OutputError::NoFileName`], [`OutputError::NoFolder`],
/// [`OutputError::TooManyLinks`].
pub fn check_output_path(path: &Path) -> Result<PathBuf, OutputError> {
    // follow a chain of symlinks (a dangling link's target is created), at most 40 hops as the kernel does;
    // a path still a link after them is a loop or a longer chain, refused (the link is never replaced)
    let mut target = path.to_path_buf();
    let mut hops = 0;
    loop {
        match std::fs::symlink_metadata(&target) {
            Ok(m) if m.file_type().is_symlink() => {
                if hops == MAX_SYMLINK_HOPS {
                    return Err(OutputError::TooManyLinks {
                        path: path.to_path_buf(),
                    });
                }
                hops += 1;
                let link = std::fs::read_link(&target).map_err(|error| OutputError::Io {
                    path: target.clone(),
                    error,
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
                    what: file_kind(m.file_type()),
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

/// `flag` and `path` as a command line spells them: `--scenario s.toml`, `--plant replay:t.csv`.
fn flag_and_path(flag: &str, path: &Path) -> String {
    let sep = if flag.ends_with(':') { "" } else { " " };
    format!("{flag}{sep}{}", path.display())
}

/// The file a resolved target names, as one path however it was spelled: its folder canonical (`od`,
/// `./od` and `od/../od` are one folder), its name as given.
fn identity(target: &Path) -> PathBuf {
    let folder = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let folder = std::fs::canonicalize(folder).unwrap_or_else(|_| folder.to_path_buf());
    folder.join(target.file_name().unwrap_or_default())
}

/// Checks the output paths of one command, each with the flag that names it, with [`check_output_path`]:
/// that no two of them are the same file, and that none is one of the files it reads (`inputs`, each with
/// its flag; followed through symlinks, however spelled): one would silently replace the other, or the
/// input (a record under its own replay's trace, a scenario under a trace).
///
/// # Errors
/// The first path's [`OutputError`], under its flag ([`OutputError::Flag`]); [`OutputError::SameFile`] or
/// [`OutputError::OverInput`] naming both flags.
pub fn check_output_paths(
    outputs: &[(&str, PathBuf)],
    inputs: &[(&str, PathBuf)],
) -> Result<(), OutputError> {
    // an input that is not there (or not a plain path) is left to its reader's error
    let read: Vec<(&str, &Path, PathBuf)> = inputs
        .iter()
        .filter_map(|(flag, p)| {
            let target = check_output_path(p).ok()?;
            target
                .is_file()
                .then(|| (*flag, p.as_path(), identity(&target)))
        })
        .collect();
    let mut seen: Vec<(&str, &Path, PathBuf)> = Vec::with_capacity(outputs.len());
    for (flag, path) in outputs {
        let target = check_output_path(path).map_err(|e| e.under(flag))?;
        let id = identity(&target);
        if let Some((input_flag, input, _)) = read.iter().find(|(_, _, other)| *other == id) {
            return Err(OutputError::OverInput {
                flag: flag.to_string(),
                path: path.clone(),
                input_flag: input_flag.to_string(),
                input: input.to_path_buf(),
            });
        }
        if let Some((first_flag, first, _)) = seen.iter().find(|(_, _, other)| *other == id) {
            return Err(OutputError::SameFile {
                first_flag: first_flag.to_string(),
                first: first.to_path_buf(),
                second_flag: flag.to_string(),
                second: path.clone(),
            });
        }
        seen.push((flag, path, id));
    }
    Ok(())
}

/// Creates the folder `--out DIR` writes into (and its parents), refusing a path that is already
/// something else (a regular file, a device) with what it is, rather than the bare `File exists`. Only
/// [`OutputSet::lock_folder`] calls it: an output folder is always locked.
///
/// # Errors
/// [`OutputError::NotFolder`] or [`OutputError::CreateFolder`], naming `flag` and the path.
fn create_output_folder(flag: &str, dir: &Path) -> Result<(), OutputError> {
    if let Ok(m) = std::fs::metadata(dir) {
        if !m.is_dir() {
            let what = if m.is_file() {
                "a regular file"
            } else {
                file_kind(m.file_type())
            };
            return Err(OutputError::NotFolder {
                flag: flag.to_string(),
                folder: dir.to_path_buf(),
                what,
            });
        }
    }
    std::fs::create_dir_all(dir).map_err(|error| OutputError::CreateFolder {
        flag: flag.to_string(),
        folder: dir.to_path_buf(),
        error,
    })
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

/// Whether `flock` failed because the file system has no locks at all (ENOTSUP/EOPNOTSUPP, ENOSYS, ENOLCK:
/// some NFS mounts, some FUSE file systems), not because of this folder: the errors cargo's own locking
/// goes on without.
fn lock_unsupported(e: &std::io::Error) -> bool {
    e.kind() == std::io::ErrorKind::Unsupported
        || e.raw_os_error().is_some_and(|n| {
            // (ENOTSUP and EOPNOTSUPP are one number on Linux, two on some other systems)
            [libc::ENOTSUP, libc::EOPNOTSUPP, libc::ENOSYS, libc::ENOLCK].contains(&n)
        })
}

/// Several output files written all or none: [`OutputSet::add`] writes each into its temporary,
/// [`OutputSet::commit`] renames them all over their targets. Dropped without a commit (an error on the
/// way), it removes its temporaries and leaves every earlier file as it was. The folders it was asked to
/// lock ([`OutputSet::lock_folder`]) stay locked until then (after the renames, after the removals).
#[derive(Debug, Default)]
pub struct OutputSet {
    staged: Vec<(PathBuf, PathBuf)>,
    /// The folders locked, canonical, each with the open folder that holds its `flock`. Declared after
    /// `staged` and released by the fields' drop, after [`Drop`] removed the temporaries.
    locks: Vec<(PathBuf, std::fs::File)>,
}

impl OutputSet {
    /// An empty set.
    pub fn new() -> OutputSet {
        OutputSet::default()
    }

    /// Creates the folder `flag` names (and its parents) and locks it for as long as this set lives: an
    /// exclusive `flock` on the folder, released when the set is committed (after its renames) or
    /// dropped. A command takes it before its work starts, so that a second deltaloop writing the same
    /// folder is refused at once, before its work, and never interleaves its files with this one's.
    /// Locking a folder the set already holds is a no-op.
    ///
    /// # Errors
    /// [`OutputError::NotFolder`] or [`OutputError::CreateFolder`] (`create_output_folder`);
    /// [`OutputError::Locked`] when another process holds the lock (it is not waited for); any other
    /// error of the lock ([`OutputError::CannotLock`]), naming the folder. A file system that has no locks (`lock_unsupported`) is not
    /// an error: the set goes on unlocked, with a warning on standard error.
    pub fn lock_folder(&mut self, flag: &str, dir: &Path) -> Result<(), OutputError> {
        use std::os::unix::fs::OpenOptionsExt as _;
        create_output_folder(flag, dir)?;
        let cannot = |error: std::io::Error| OutputError::CannotLock {
            flag: flag.to_string(),
            folder: dir.to_path_buf(),
            error,
        };
        let id = std::fs::canonicalize(dir).map_err(cannot)?;
        if self.locks.iter().any(|(locked, _)| *locked == id) {
            return Ok(());
        }
        // O_DIRECTORY: should the path have been swapped for something else (a FIFO would block the
        // open), the open fails at once; a folder opens read-only, and flock needs no more
        let folder = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_DIRECTORY)
            .open(&id)
            .map_err(cannot)?;
        match folder.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(OutputError::Locked {
                    flag: flag.to_string(),
                    folder: dir.to_path_buf(),
                })
            }
            Err(std::fs::TryLockError::Error(e)) if lock_unsupported(&e) => {
                // As cargo does on such file systems (some NFS mounts): go on unlocked, and say so once
                // (the folder is kept as held). The files are still written all or none, by rename; what
                // is lost is only the refusal of a second deltaloop writing at the same time.
                use std::io::Write as _;
                let _ = writeln!(
                    std::io::stderr(),
                    "warning: {flag} {}: this file system cannot lock the folder ({e}): another deltaloop \
                     writing into it at the same time is not kept out",
                    dir.display()
                );
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(cannot(e)),
        }
        self.locks.push((id, folder));
        Ok(())
    }

    /// `path` resolved ([`check_output_path`]), refused if the set already holds that file.
    fn new_target(&self, path: &Path) -> Result<PathBuf, OutputError> {
        let target = check_output_path(path)?;
        let id = identity(&target);
        if self.staged.iter().any(|(_, t)| identity(t) == id) {
            return Err(OutputError::Twice { path: target });
        }
        Ok(target)
    }

    /// Writes `bytes` into a temporary beside `path` (checked with [`check_output_path`]).
    ///
    /// # Errors
    /// The path's [`OutputError`], or the I/O error of the temporary.
    pub fn add(&mut self, path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
        let target = self.new_target(path)?;
        let tmp = temporary_beside(&target, self.staged.len());
        if let Err(source) = write_temporary(&tmp, bytes) {
            let _ = std::fs::remove_file(&tmp);
            return Err(OutputError::Io {
                path: path.to_path_buf(),
                error: source,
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
        let target = self.new_target(path)?;
        let tmp = temporary_beside(&target, self.staged.len());
        let io = |error| OutputError::Io {
            path: path.to_path_buf(),
            error,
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
                        error: source,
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
pub(crate) mod tests {
    use super::*;

    /// A fresh, empty scratch folder for the unit tests of the root crate, `deltaloop-NAME-PID`.
    pub(crate) fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("deltaloop-{name}-{}", std::process::id()));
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
        let dir = scratch("files-whole");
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
        let dir = scratch("files-fifo");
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
        let dir = scratch("files-link");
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
    fn a_symlink_loop_or_a_chain_past_forty_is_refused_and_no_link_is_replaced() {
        let dir = scratch("files-loop");
        std::os::unix::fs::symlink("b", dir.join("a")).unwrap();
        std::os::unix::fs::symlink("a", dir.join("b")).unwrap();
        let e = write_atomic(&dir.join("a"), b"x").unwrap_err();
        assert!(
            e.to_string().contains("more than 40 levels of symlinks"),
            "{e}"
        );
        // a chain l1 -> l2 -> ... -> l41 -> file: 41 hops, one more than the kernel follows
        std::fs::write(dir.join("file"), b"old").unwrap();
        for i in 1..=41 {
            let next = if i == 41 {
                "file".to_string()
            } else {
                format!("l{}", i + 1)
            };
            std::os::unix::fs::symlink(next, dir.join(format!("l{i}"))).unwrap();
        }
        assert!(write_atomic(&dir.join("l1"), b"x").is_err());
        // 40 hops are followed, as the kernel does
        write_atomic(&dir.join("l2"), b"new").unwrap();
        assert_eq!(std::fs::read(dir.join("file")).unwrap(), b"new");
        for name in ["a", "b", "l1", "l2", "l41"] {
            let ft = std::fs::symlink_metadata(dir.join(name))
                .unwrap()
                .file_type();
            assert!(ft.is_symlink(), "{name} is no longer a link");
        }
        assert_eq!(names(&dir).len(), 2 + 41 + 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn two_outputs_on_one_file_are_refused_however_the_path_is_spelled() {
        let dir = scratch("files-same");
        std::fs::create_dir_all(dir.join("od")).unwrap();
        std::os::unix::fs::symlink("od/t.csv", dir.join("alias")).unwrap();
        let spelled = |p: &str| dir.join(p);
        let e = check_output_paths(
            &[
                ("--record", spelled("od/t.csv")),
                ("--trace", spelled("od/../od/./t.csv")),
            ],
            &[],
        )
        .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("--trace") && msg.contains("the same file as --record"),
            "{msg}"
        );
        let e = check_output_paths(
            &[
                ("--trace", spelled("od/t.csv")),
                ("--record", spelled("alias")),
            ],
            &[],
        )
        .unwrap_err();
        assert!(e.to_string().contains("--record"), "{e}");
        // distinct files pass, and nothing was written by the checks
        check_output_paths(
            &[
                ("--trace", spelled("od/t.csv")),
                ("--record", spelled("od/r.bin")),
            ],
            &[],
        )
        .unwrap();
        // an output on a file the command reads: refused, through a link too; an absent input is the
        // reader's business
        std::fs::write(spelled("od/scenario.toml"), b"name = 'kept'").unwrap();
        std::os::unix::fs::symlink("od/scenario.toml", dir.join("sc-link")).unwrap();
        let inputs = [
            ("--scenario", spelled("od/scenario.toml")),
            ("--replay", spelled("od/missing.bin")),
        ];
        let e = check_output_paths(&[("--trace", spelled("sc-link"))], &inputs).unwrap_err();
        assert!(
            e.to_string()
                .contains("the same file as the input --scenario"),
            "{e}"
        );
        check_output_paths(&[("--trace", spelled("od/missing-not.bin"))], &inputs).unwrap();
        assert_eq!(
            std::fs::read(spelled("od/scenario.toml")).unwrap(),
            b"name = 'kept'"
        );
        std::fs::remove_file(spelled("od/scenario.toml")).unwrap();
        // a set refuses a second output on a file it already holds, and writes neither
        {
            let mut set = OutputSet::new();
            set.add(&spelled("od/t.csv"), b"first").unwrap();
            let e = set.add(&spelled("alias"), b"second").unwrap_err();
            assert!(matches!(e, OutputError::Twice { .. }), "{e}");
        }
        assert!(names(&dir.join("od")).is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The errors of a file system without locks (as NFS without a lock manager and some FUSE file systems
    /// give them) let the set go on unlocked; a lock that fails for another reason (here EBADF, EIO) does
    /// not.
    #[test]
    fn only_a_file_system_without_locks_goes_on_unlocked() {
        use std::io::{Error, ErrorKind};
        for errno in [libc::ENOTSUP, libc::EOPNOTSUPP, libc::ENOSYS, libc::ENOLCK] {
            assert!(
                super::lock_unsupported(&Error::from_raw_os_error(errno)),
                "{errno}"
            );
        }
        assert!(super::lock_unsupported(&Error::from(
            ErrorKind::Unsupported
        )));
        for errno in [libc::EBADF, libc::EIO, libc::EINTR, libc::EWOULDBLOCK] {
            assert!(
                !super::lock_unsupported(&Error::from_raw_os_error(errno)),
                "{errno}"
            );
        }
    }

    /// Two sets on one folder: the second is refused at once, naming the folder, while the first holds
    /// it (its set intact), and may lock it once the first has committed or been dropped.
    #[test]
    fn a_locked_folder_refuses_a_second_set_until_the_first_is_done() {
        let dir = scratch("files-lock");
        let out = dir.join("out");
        let mut first = OutputSet::new();
        first.lock_folder("--out", &out).unwrap();
        // the same folder however spelled, in the same set: held already
        first.lock_folder("--out", &dir.join("out/../out")).unwrap();
        first.add(&out.join("a"), b"first a").unwrap();
        first.add(&out.join("b"), b"first b").unwrap();
        let mut second = OutputSet::new();
        let e = second.lock_folder("--out", &out).unwrap_err().to_string();
        assert!(
            e.contains(&out.display().to_string()) && e.contains("another deltaloop holds"),
            "{e}"
        );
        first.commit().unwrap();
        assert_eq!(std::fs::read(out.join("a")).unwrap(), b"first a");
        assert_eq!(names(&out), ["a", "b"]);
        // released by the commit; a set dropped without one releases it too
        second.lock_folder("--out", &out).unwrap();
        drop(second);
        let mut third = OutputSet::new();
        third.lock_folder("--out", &out).unwrap();
        third.add(&out.join("a"), b"third a").unwrap();
        third.commit().unwrap();
        assert_eq!(std::fs::read(out.join("a")).unwrap(), b"third a");
        // the lock adds no file to the folder
        assert_eq!(names(&out), ["a", "b"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_set_writes_all_or_none() {
        let dir = scratch("files-set");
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
