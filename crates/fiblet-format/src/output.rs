//! The one way every output file is written: a temporary file beside the target (so that the
//! rename never crosses file systems), created with mode `0666 & !umask` like any other file
//! the user makes, and renamed onto the target by [`OutputFile::commit`]. Dropped without a
//! commit, it is removed.
//!
//! The target `-` is standard output: the finished file is copied there instead of renamed.
//!
//! Every temporary file is also registered process-wide, so that a program can
//! - remove them all when it is interrupted ([`remove_all`], from a signal-handling thread),
//! - make its outputs all-or-nothing: after [`defer_commits`], a commit only syncs the file and
//!   keeps it aside; [`commit_deferred`] renames every kept file onto its target once the whole
//!   command has succeeded, and [`remove_all`] drops them when it has not.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use crate::FormatError;

/// Prefix of every temporary output file (hidden, and recognisable as ours).
pub const TEMP_PREFIX: &str = ".fiblet-tmp-";

struct Registry {
    /// Temporary files on disk (pending or deferred), removed by [`remove_all`].
    live: Vec<PathBuf>,
    /// Whether commits wait for [`commit_deferred`].
    defer: bool,
    /// Committed files waiting for [`commit_deferred`], in commit order.
    deferred: Vec<(tempfile::TempPath, PathBuf)>,
}

static REGISTRY: Mutex<Registry> = Mutex::new(Registry {
    live: Vec::new(),
    defer: false,
    deferred: Vec::new(),
});

fn registry() -> MutexGuard<'static, Registry> {
    // a panic elsewhere must not keep the clean-up from running
    REGISTRY.lock().unwrap_or_else(|e| e.into_inner())
}

fn unregister(reg: &mut Registry, tmp: &Path) {
    if let Some(i) = reg.live.iter().position(|p| p == tmp) {
        reg.live.swap_remove(i);
    }
}

/// An output being written: a temporary file beside its target.
pub struct OutputFile {
    tmp: Option<tempfile::NamedTempFile>,
    path: PathBuf,
}

impl OutputFile {
    /// Starts an output for `path` (nothing at `path` changes before [`OutputFile::commit`]).
    pub fn create(path: &Path) -> Result<OutputFile, FormatError> {
        let dir = match path.parent() {
            // `-`: standard output, through a temporary file in the temporary folder
            _ if is_stdout(path) => std::env::temp_dir(),
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let mut b = tempfile::Builder::new();
        b.prefix(TEMP_PREFIX);
        // tempfile's own default is 0600; open(2) applies the umask to this mode
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            b.permissions(std::fs::Permissions::from_mode(0o666));
        }
        // registered while the registry is held, so that a signal's clean-up sees every file
        let mut reg = registry();
        let tmp = b.tempfile_in(&dir).map_err(|e| FormatError::io(path, e))?;
        reg.live.push(tmp.path().to_path_buf());
        Ok(OutputFile {
            tmp: Some(tmp),
            path: path.to_path_buf(),
        })
    }

    /// The target path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn tmp(&self) -> &tempfile::NamedTempFile {
        // `tmp` is `None` only inside `commit` and `drop`
        self.tmp.as_ref().unwrap_or_else(|| unreachable!())
    }

    /// The temporary file.
    pub fn as_file(&self) -> &File {
        self.tmp().as_file()
    }

    /// The temporary file, to write or seek.
    pub fn as_file_mut(&mut self) -> &mut File {
        self.tmp
            .as_mut()
            .unwrap_or_else(|| unreachable!())
            .as_file_mut()
    }

    /// A second handle on the temporary file (its own position).
    pub fn reopen(&self) -> Result<File, FormatError> {
        self.tmp()
            .reopen()
            .map_err(|e| FormatError::io(&self.path, e))
    }

    /// Writes `bytes` at `pos` (counts patched after streaming).
    pub fn patch_at(&mut self, pos: u64, bytes: &[u8]) -> Result<(), FormatError> {
        let path = self.path.clone();
        let f = self.as_file_mut();
        f.seek(SeekFrom::Start(pos))
            .and_then(|_| f.write_all(bytes))
            .map_err(|e| FormatError::io(&path, e))
    }

    /// Flushes the file to disk and renames it onto the target, or, after [`defer_commits`],
    /// keeps it for [`commit_deferred`].
    pub fn commit(mut self) -> Result<(), FormatError> {
        let path = self.path.clone();
        let tmp = self.tmp.take().unwrap_or_else(|| unreachable!());
        tmp.as_file()
            .sync_all()
            .map_err(|e| FormatError::io(&path, e))?;
        let tmp_path = tmp.into_temp_path();
        let mut reg = registry();
        if reg.defer {
            reg.deferred.push((tmp_path, path));
            return Ok(());
        }
        unregister(&mut reg, &tmp_path);
        land(tmp_path, &path)
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.as_file_mut().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.as_file_mut().flush()
    }
}

impl Seek for OutputFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.as_file_mut().seek(pos)
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        if let Some(tmp) = self.tmp.take() {
            let mut reg = registry();
            unregister(&mut reg, tmp.path());
            // dropping the NamedTempFile removes it
        }
    }
}

/// Writes a whole output from memory through an [`OutputFile`].
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), FormatError> {
    let mut out = OutputFile::create(path)?;
    out.write_all(bytes).map_err(|e| FormatError::io(path, e))?;
    out.commit()
}

/// From now on, [`OutputFile::commit`] keeps files aside until [`commit_deferred`].
pub fn defer_commits() {
    registry().defer = true;
}

/// Renames every deferred output onto its target, in commit order, and stops deferring. A
/// failed rename removes the outputs not yet renamed.
pub fn commit_deferred() -> Result<(), FormatError> {
    let mut reg = registry();
    reg.defer = false;
    let deferred = std::mem::take(&mut reg.deferred);
    let mut result = Ok(());
    for (tmp, path) in deferred {
        unregister(&mut reg, &tmp);
        if result.is_err() {
            drop(tmp);
            continue;
        }
        result = land(tmp, &path);
    }
    result
}

/// Whether `path` is `-`, standard output.
pub fn is_stdout(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// Renames a finished temporary file onto its target, or copies it to standard output (and
/// removes it) when the target is `-`.
fn land(tmp: tempfile::TempPath, path: &Path) -> Result<(), FormatError> {
    if is_stdout(path) {
        let what = Path::new("standard output");
        let mut f = File::open(&tmp).map_err(|e| FormatError::io(what, e))?;
        let out = std::io::stdout();
        let mut out = out.lock();
        std::io::copy(&mut f, &mut out)
            .and_then(|_| out.flush())
            .map_err(|e| FormatError::io(what, e))?;
        drop(tmp);
        return Ok(());
    }
    let on_disk = tmp.to_path_buf();
    if let Err(e) = tmp.persist(path) {
        // the temporary file is removed with `e.path`; say what failed about the target
        drop(e.path);
        let _ = std::fs::remove_file(&on_disk);
        return Err(FormatError::io(path, e.error));
    }
    Ok(())
}

/// The registry, held: see [`remove_all`].
pub struct Held(#[allow(dead_code)] MutexGuard<'static, Registry>);

/// Removes every temporary output file of this process (unfinished or deferred) and returns
/// how many there were. The registry stays locked while the [`Held`] returned with them lives,
/// so that a caller about to exit (a signal handler's thread) can keep the rest of the program
/// from starting new files: it exits while holding it.
pub fn remove_all() -> (usize, Held) {
    let mut reg = registry();
    for (tmp, _) in std::mem::take(&mut reg.deferred) {
        // removed below with the others, and counted
        let _ = tmp.keep();
    }
    let mut n = 0;
    for p in std::mem::take(&mut reg.live) {
        if std::fs::remove_file(&p).is_ok() {
            n += 1;
        }
    }
    (n, Held(reg))
}
