//! Writing outputs safely: never onto an input, never a torn file.
//!
//! Every file a command writes goes through here:
//! - [`ensure_not_input`] refuses an output that is one of the command's inputs — the same file,
//!   whether named directly, through a symlink or a hard link (same device and inode), so
//!   `estimate --out log.csv --log log.csv` cannot destroy the log;
//! - [`AtomicFile`] (and the one-call forms [`write()`] and [`write_with`]) writes into a temporary
//!   file in the destination's folder and renames it into place when complete, so a failed or
//!   interrupted run leaves the previous file (or none), never half of a new one. A rename within
//!   one folder is atomic on POSIX file systems.
//!
//! A destination that exists and is not a regular file (`/dev/null`, a named pipe) is written
//! directly: there is nothing to replace atomically, and a rename would replace the device node.
//! A destination that is a symlink is resolved first, so the link stays and its target is
//! replaced.
//!
//! # Example
//! ```
//! use sensorless::io::atomic::{ensure_not_input, AtomicFile};
//! use std::io::Write;
//! let dir = std::env::temp_dir().join(format!("sensorless_atomic_doc_{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let (log, out) = (dir.join("log.csv"), dir.join("est.csv"));
//! std::fs::write(&log, "t\n0\n").unwrap();
//! assert!(ensure_not_input(&log, "--out", &[("--log", &log)]).is_err());
//! ensure_not_input(&out, "--out", &[("--log", &log)]).unwrap();
//! let mut f = AtomicFile::create(&out).unwrap();
//! writeln!(f, "t,fx").unwrap();
//! assert!(!out.exists(), "nothing at the destination before the commit");
//! f.commit().unwrap();
//! assert_eq!(std::fs::read_to_string(&out).unwrap(), "t,fx\n");
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use thiserror::Error;

/// Why an output could not be written.
#[derive(Debug, Error)]
pub enum AtomicError {
    /// The output is one of the command's inputs.
    #[error("{flag} {output}: is the same file as {input_flag} {input}: refusing to write onto an input (choose another output file)")]
    SameFile {
        /// The output's flag, e.g. `--out`.
        flag: String,
        /// The output as given.
        output: String,
        /// The input's flag, e.g. `--log`.
        input_flag: String,
        /// The input as given.
        input: String,
    },
    /// The temporary file (or the destination itself) could not be created.
    #[error("{path}: cannot create: {source}")]
    Create {
        /// The destination.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Writing failed (disk full, I/O error).
    #[error("{path}: cannot write: {source}")]
    Write {
        /// The destination.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The finished file could not be renamed into place.
    #[error("{path}: cannot replace it with the new file: {source}")]
    Rename {
        /// The destination.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// Whether `a` and `b` name the same existing file (after symlinks; hard links included).
pub fn same_file(a: &Path, b: &Path) -> bool {
    let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let _ = (&ma, &mb);
        ma.dev() == mb.dev() && ma.ino() == mb.ino()
    }
    #[cfg(not(unix))]
    {
        let _ = (ma, mb);
        match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
            (Ok(x), Ok(y)) => x == y,
            _ => false,
        }
    }
}

/// Refuses `output` (given by `flag`) when it is the same file as one of `inputs`, each given
/// as `(its flag, its path)`. An input `-` (stdin) is compared through `/dev/stdin` where that
/// exists, so `--log - < log.csv --out log.csv` is refused too. A device such as `/dev/null`
/// is never refused: writing to it destroys nothing.
///
/// # Errors
/// [`AtomicError::SameFile`] naming both flags and paths.
pub fn ensure_not_input(
    output: &Path,
    flag: &str,
    inputs: &[(&str, &Path)],
) -> Result<(), AtomicError> {
    if !is_regular_or_absent(output) {
        return Ok(());
    }
    for (input_flag, input) in inputs {
        let resolved: &Path = if input.as_os_str() == "-" {
            Path::new("/dev/stdin")
        } else {
            input
        };
        if same_file(output, resolved) {
            return Err(AtomicError::SameFile {
                flag: flag.to_string(),
                output: output.display().to_string(),
                input_flag: input_flag.to_string(),
                input: input.display().to_string(),
            });
        }
    }
    Ok(())
}

/// Whether `path` is a regular file or does not exist (following symlinks).
fn is_regular_or_absent(path: &Path) -> bool {
    match std::fs::metadata(path) {
        Ok(m) => m.is_file(),
        Err(_) => true,
    }
}

/// Distinguishes the temporary files of one process.
static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A temporary file beside `dest` (same folder: the rename stays within one file system),
/// created exclusively. Returns its path and the open file.
fn create_temp(dest: &Path) -> Result<(PathBuf, File), AtomicError> {
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_string());
    let dir = match dest.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut last = None;
    for _ in 0..16 {
        let k = COUNTER.fetch_add(1, Ordering::Relaxed);
        let temp = dir.join(format!(".{name}.{}-{k}.tmp", std::process::id()));
        match OpenOptions::new().write(true).create_new(true).open(&temp) {
            Ok(f) => return Ok((temp, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some(e),
            Err(e) => {
                return Err(AtomicError::Create {
                    path: dest.display().to_string(),
                    source: e,
                })
            }
        }
    }
    Err(AtomicError::Create {
        path: dest.display().to_string(),
        source: last.unwrap_or_else(|| std::io::Error::other("no free temporary name")),
    })
}

/// An output file being written: bytes go to a temporary file beside the destination, which
/// [`AtomicFile::commit`] renames into place. Dropped without a commit (an error, a panic), the
/// temporary file is removed and the destination is untouched.
#[derive(Debug)]
pub struct AtomicFile {
    /// The destination as given (for messages).
    shown: String,
    /// Where the file goes (a symlink resolved to its target).
    dest: PathBuf,
    /// The temporary file; `None` when writing directly to a device or pipe.
    temp: Option<PathBuf>,
    file: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `dest`.
    ///
    /// # Errors
    /// [`AtomicError::Create`] when the temporary file (or the device) cannot be opened.
    pub fn create(dest: &Path) -> Result<Self, AtomicError> {
        let shown = dest.display().to_string();
        let create = |source| AtomicError::Create {
            path: shown.clone(),
            source,
        };
        if !is_regular_or_absent(dest) {
            if std::fs::metadata(dest).is_ok_and(|m| m.is_dir()) {
                return Err(create(std::io::Error::other("is a folder")));
            }
            let f = OpenOptions::new().write(true).open(dest).map_err(create)?;
            return Ok(Self {
                shown,
                dest: dest.to_path_buf(),
                temp: None,
                file: Some(BufWriter::with_capacity(1 << 16, f)),
            });
        }
        let dest = std::fs::canonicalize(dest).unwrap_or_else(|_| dest.to_path_buf());
        let (temp, f) = create_temp(&dest)?;
        // keep the permissions of the file being replaced
        if let Ok(m) = std::fs::metadata(&dest) {
            let _ = f.set_permissions(m.permissions());
        }
        Ok(Self {
            shown,
            dest,
            temp: Some(temp),
            file: Some(BufWriter::with_capacity(1 << 16, f)),
        })
    }

    /// The destination as given.
    pub fn path(&self) -> &str {
        &self.shown
    }

    /// Flushes, and renames the temporary file onto the destination.
    ///
    /// # Errors
    /// [`AtomicError::Write`] when the last bytes cannot be written, [`AtomicError::Rename`]
    /// when the rename fails; either way the destination is untouched.
    pub fn commit(mut self) -> Result<(), AtomicError> {
        let write = |source| AtomicError::Write {
            path: self.shown.clone(),
            source,
        };
        let file = self.file.take().expect("an open file until commit");
        let file = file.into_inner().map_err(|e| write(e.into_error()))?;
        if self.temp.is_some() {
            file.sync_all().map_err(write)?;
        }
        drop(file);
        if let Some(temp) = self.temp.take() {
            if let Err(source) = std::fs::rename(&temp, &self.dest) {
                let _ = std::fs::remove_file(&temp);
                return Err(AtomicError::Rename {
                    path: self.shown.clone(),
                    source,
                });
            }
        }
        Ok(())
    }

    /// A write error of this file, as an [`AtomicError`] naming it.
    pub fn error(&self, source: std::io::Error) -> AtomicError {
        AtomicError::Write {
            path: self.shown.clone(),
            source,
        }
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file.as_mut().expect("open until commit").write(buf)
    }

    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.file
            .as_mut()
            .expect("open until commit")
            .write_all(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.as_mut().expect("open until commit").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if let Some(temp) = self.temp.take() {
            self.file = None;
            let _ = std::fs::remove_file(temp);
        }
    }
}

/// Writes `bytes` to `dest` atomically.
///
/// # Errors
/// As [`AtomicFile::create`], [`AtomicFile::commit`], and [`AtomicError::Write`].
pub fn write(dest: &Path, bytes: &[u8]) -> Result<(), AtomicError> {
    let mut f = AtomicFile::create(dest)?;
    f.write_all(bytes).map_err(|e| f.error(e))?;
    f.commit()
}

/// For a writer that only takes a path (a plotting backend): `fill` writes the file at the
/// temporary path it is given, which is then renamed onto `dest`; if `fill` fails, `dest` is
/// untouched and its error is returned.
///
/// # Errors
/// `fill`'s error, or an [`AtomicError`] converted into `E`.
pub fn write_with<E: From<AtomicError>>(
    dest: &Path,
    fill: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    let f = AtomicFile::create(dest)?;
    match &f.temp {
        Some(temp) => {
            let temp = temp.clone();
            fill(&temp)?;
            // `fill` replaced the file's contents at that path; the rename takes whatever is there
            let mut f = f;
            f.file = None;
            let temp = f.temp.take().expect("a temporary file");
            std::fs::rename(&temp, &f.dest).map_err(|source| {
                let _ = std::fs::remove_file(&temp);
                AtomicError::Rename {
                    path: f.shown.clone(),
                    source,
                }
                .into()
            })
        }
        None => {
            let dest = f.dest.clone();
            drop(f);
            fill(&dest)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("sensorless_atomic_{tag}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn entries(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn dropped_without_commit_leaves_the_old_file_and_no_temporary() {
        let d = dir("drop");
        let p = d.join("a.csv");
        std::fs::write(&p, "old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"new, half").unwrap();
            f.flush().unwrap();
            assert_eq!(entries(&d).len(), 2, "the temporary file beside it");
        }
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(entries(&d), ["a.csv"]);
        write(&p, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        assert_eq!(entries(&d), ["a.csv"]);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn symlinks_and_hard_links_are_the_same_file() {
        let d = dir("links");
        let log = d.join("log.csv");
        std::fs::write(&log, "data").unwrap();
        let sym = d.join("sym.csv");
        std::os::unix::fs::symlink(&log, &sym).unwrap();
        let hard = d.join("hard.csv");
        std::fs::hard_link(&log, &hard).unwrap();
        let other = d.join("other.csv");
        std::fs::write(&other, "data").unwrap();
        for p in [&log, &sym, &hard] {
            let e = ensure_not_input(p, "--out", &[("--urdf", &other), ("--log", &log)])
                .unwrap_err()
                .to_string();
            assert!(e.contains("--log") && e.contains("refusing"), "{e}");
        }
        ensure_not_input(&other, "--out", &[("--log", &log)]).unwrap();
        ensure_not_input(&d.join("new.csv"), "--out", &[("--log", &log)]).unwrap();
        // writing through the symlink replaces its target and keeps the link
        write(&sym, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&sym)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_to_string(&log).unwrap(), "new");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn write_with_renames_what_the_path_writer_wrote() {
        let d = dir("with");
        let p = d.join("fig.svg");
        std::fs::write(&p, "old").unwrap();
        let io = |e: std::io::Error| AtomicError::Write {
            path: "fig.svg".into(),
            source: e,
        };
        write_with(&p, |t| std::fs::write(t, "svg").map_err(io)).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "svg");
        // a failing writer leaves the old file and no temporary
        let r: Result<(), AtomicError> = write_with(&p, |t| {
            std::fs::write(t, "half").map_err(io)?;
            Err(io(std::io::Error::other("disk full")))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "svg");
        assert_eq!(entries(&d), ["fig.svg"]);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
