//! The output writer every command goes through: nothing it writes destroys what it lands on,
//! and nothing half-written is left behind.
//!
//! ## One file ([`write`], [`check_file`])
//! A path is looked at *as the user meant it* ([`resolve`]):
//!
//! - `-` is stdout. The command's own report then goes to stderr ([`crate::console`]).
//! - A character or block device or a FIFO (`/dev/null`, `/dev/stdout`, a named pipe) is written
//!   *through*: opened for writing, never created, truncated or replaced.
//! - A symbolic link is followed (a chain of them, up to 40) and its target is written; the link
//!   stays a link. A dangling link creates its target.
//! - A regular file (or nothing) is written atomically: to a hidden temporary name beside the
//!   target, then renamed over it; a file is complete or absent.
//! - A directory, a socket, and any file that is one of the run's inputs (the same device and
//!   inode as a file the run read, [`note_input`]) are refused, before the work where possible
//!   ([`check_file`]) and again at the write.
//!
//! ## A set of files ([`OutputSet`])
//! `calibrate`, `record` and `synth` build their outputs in a temporary folder beside `--out` and
//! swap it in at once when complete (`renameat2(RENAME_EXCHANGE)` where the file system has it,
//! else two renames under the cleanup lock); the previous set is then removed. An error or an
//! interrupted run leaves the previous set as it was. An existing `--out` is replaced only when
//! it holds nothing but the names the command itself writes, so a mistyped `--out ~` is refused
//! rather than swapped away.
//!
//! ## Interruption ([`install_signal_cleanup`])
//! Every temporary file and folder is registered while it exists ([`TempGuard`]). On SIGINT or
//! SIGTERM a thread takes the registry's lock (so no rename or swap is cut in half), removes
//! what is registered and exits with 128 + the signal (130, 143).

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};

use anyhow::{bail, Context, Result};

/// The temporary files and folders that exist now, removed on SIGINT / SIGTERM.
static TEMPS: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
/// `(device, inode)` of every file the run has read or named as an input, with the path it was
/// noted under (an inode freed by a deleted input and reused by a new file is not an input).
static INPUTS: Mutex<Option<HashMap<(u64, u64), PathBuf>>> = Mutex::new(None);
static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

fn temps() -> MutexGuard<'static, Vec<PathBuf>> {
    TEMPS.lock().unwrap_or_else(|e| e.into_inner())
}

fn dev_ino(m: &std::fs::Metadata) -> (u64, u64) {
    use std::os::unix::fs::MetadataExt;
    (m.dev(), m.ino())
}

/// Records `path` (followed through links) as one of the run's inputs: no output may land on
/// it. Readers call it for every file they open; commands call it for what they name. A path
/// that does not exist is ignored.
pub fn note_input(path: &Path) {
    if let Ok(m) = std::fs::metadata(path) {
        INPUTS
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get_or_insert_with(HashMap::new)
            .insert(dev_ino(&m), path.to_path_buf());
    }
}

fn is_input(m: &std::fs::Metadata) -> bool {
    let key = dev_ino(m);
    let noted = INPUTS
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .as_ref()
        .and_then(|s| s.get(&key).cloned());
    noted.is_some_and(|p| std::fs::metadata(p).is_ok_and(|n| dev_ino(&n) == key))
}

/// Where the bytes for an output path go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// `-`: standard output.
    Stdout,
    /// A device or FIFO (the link's target if the path was a link): opened and written, never
    /// replaced.
    Through(PathBuf),
    /// A regular file or nothing yet (the link's target if the path was a link): written
    /// atomically.
    File(PathBuf),
}

/// `path` with every symbolic link of its last component followed (at most 40); a dangling
/// link gives the path it points to.
pub fn follow_links(path: &Path) -> Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let t = std::fs::read_link(&p)
                    .with_context(|| format!("{}: cannot read the link", p.display()))?;
                p = if t.is_absolute() {
                    t
                } else {
                    p.parent().unwrap_or(Path::new("")).join(t)
                };
            }
            _ => return Ok(p),
        }
    }
    bail!("{}: more than 40 symbolic links in a row", path.display())
}

/// What writing `path` (given with `flag`, for the errors) would do, or why it must not be
/// written: a directory, a socket, or one of the run's inputs.
pub fn resolve(path: &Path, flag: &str) -> Result<Target> {
    use std::os::unix::fs::FileTypeExt;
    if path.as_os_str().is_empty() {
        bail!("{flag}: empty path");
    }
    if path.as_os_str() == "-" {
        return Ok(Target::Stdout);
    }
    let real = follow_links(path).with_context(|| format!("{flag} {}", path.display()))?;
    let shown = if real == path {
        path.display().to_string()
    } else {
        format!("{} (a link to {})", path.display(), real.display())
    };
    match std::fs::metadata(&real) {
        Ok(m) => {
            if is_input(&m) {
                bail!("{flag} {shown}: is one of this run's inputs; refusing to overwrite it");
            }
            let t = m.file_type();
            if t.is_dir() {
                bail!("{flag} {shown}: is a directory, expected a file name");
            }
            if t.is_socket() {
                bail!("{flag} {shown}: is a socket; only files, devices and FIFOs are written");
            }
            if t.is_char_device() || t.is_block_device() || t.is_fifo() {
                return Ok(Target::Through(real));
            }
            Ok(Target::File(real))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Target::File(real)),
        Err(e) => bail!("{flag} {shown}: {e}"),
    }
}

fn parent_of(p: &Path) -> &Path {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// A hidden temporary name beside `path`: `.NAME.partial-PID-N` (an extension no reader lists).
pub fn temp_beside(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    let n = TMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.partial-{}-{n}", std::process::id()))
}

fn probe_dir(dir: &Path, flag: &str, target: &Path) -> Result<()> {
    let probe = TempGuard::new(temp_beside(&dir.join("probe")));
    match std::fs::File::create(probe.path()) {
        Ok(_) => Ok(()),
        Err(e) => bail!(
            "{flag} {}: cannot write into {} ({e})",
            target.display(),
            dir.display()
        ),
    }
}

/// Checks, before the work, that `path` (given with `flag`) can be written under the rules of
/// the module doc: `-` claims stdout for it (the report moves to stderr); a device or FIFO must
/// be writable; a file's directory must exist and take a new file.
pub fn check_file(path: &Path, flag: &str) -> Result<()> {
    match resolve(path, flag)? {
        Target::Stdout => {
            crate::console::claim_stdout();
            Ok(())
        }
        // A FIFO is not opened to check it: its reader would take the close for the end of
        // the data. Its write permission is asked of the kernel instead.
        Target::Through(p) if is_fifo(&p) => {
            use std::os::unix::ffi::OsStrExt;
            let c = std::ffi::CString::new(p.as_os_str().as_bytes())?;
            // SAFETY: a valid NUL-terminated path; access(2) only reads it.
            if unsafe { libc::access(c.as_ptr(), libc::W_OK) } != 0 {
                let e = std::io::Error::last_os_error();
                bail!("{flag} {}: cannot be written ({e})", path.display());
            }
            Ok(())
        }
        Target::Through(p) => std::fs::OpenOptions::new()
            .write(true)
            .custom_flags_nonblock()
            .open(&p)
            .map(drop)
            .with_context(|| format!("{flag} {}: cannot be written", path.display())),
        Target::File(p) => {
            let dir = parent_of(&p);
            if !dir.is_dir() {
                bail!(
                    "{flag} {}: the directory {} does not exist",
                    path.display(),
                    dir.display()
                );
            }
            probe_dir(dir, flag, path)
        }
    }
}

fn is_fifo(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::metadata(p).is_ok_and(|m| m.file_type().is_fifo())
}

trait NonBlock {
    fn custom_flags_nonblock(&mut self) -> &mut Self;
}

impl NonBlock for std::fs::OpenOptions {
    fn custom_flags_nonblock(&mut self) -> &mut Self {
        use std::os::unix::fs::OpenOptionsExt;
        self.custom_flags(libc::O_NONBLOCK)
    }
}

/// Writes `bytes` to `path` under the rules of the module doc. Errors name `path`.
pub fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    let ctx = || format!("writing {}", path.display());
    match resolve(path, "output")? {
        Target::Stdout => {
            let mut o = std::io::stdout().lock();
            o.write_all(bytes)
                .and_then(|()| o.flush())
                .with_context(ctx)
        }
        Target::Through(p) => std::fs::OpenOptions::new()
            .write(true)
            .open(&p)
            .and_then(|mut f| f.write_all(bytes).and_then(|()| f.flush()))
            .with_context(ctx),
        Target::File(p) => {
            let tmp = TempGuard::new(temp_beside(&p));
            (|| -> std::io::Result<()> {
                let mut f = std::fs::File::create(tmp.path())?;
                f.write_all(bytes)?;
                f.sync_data()?;
                drop(f);
                tmp.rename_to(&p)
            })()
            .with_context(ctx)
        }
    }
}

/// A temporary file or folder that exists while the guard does: registered for removal on
/// SIGINT / SIGTERM, removed on drop unless [`TempGuard::rename_to`] moved it into place.
#[derive(Debug)]
pub struct TempGuard {
    path: PathBuf,
    armed: bool,
}

impl TempGuard {
    /// Registers `path` (not yet created).
    pub fn new(path: PathBuf) -> Self {
        temps().push(path.clone());
        Self { path, armed: true }
    }

    /// The temporary path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Renames the temporary file over `dest` and forgets it, under the cleanup lock (a signal
    /// waits for the rename to finish).
    pub fn rename_to(mut self, dest: &Path) -> std::io::Result<()> {
        let mut t = temps();
        std::fs::rename(&self.path, dest)?;
        t.retain(|p| p != &self.path);
        self.armed = false;
        Ok(())
    }
}

fn remove_any(p: &Path) {
    match std::fs::symlink_metadata(p) {
        Ok(m) if m.is_dir() => {
            let _ = std::fs::remove_dir_all(p);
        }
        Ok(_) => {
            let _ = std::fs::remove_file(p);
        }
        Err(_) => {}
    }
}

impl Drop for TempGuard {
    fn drop(&mut self) {
        if self.armed {
            let mut t = temps();
            remove_any(&self.path);
            t.retain(|p| p != &self.path);
        }
    }
}

/// Installs the SIGINT / SIGTERM handler of the module doc. Call once, first thing in `main`.
pub fn install_signal_cleanup() -> Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
        .context("installing the SIGINT / SIGTERM handler")?;
    std::thread::Builder::new()
        .name("signal-cleanup".into())
        .spawn(move || {
            if let Some(sig) = signals.forever().next() {
                let t = temps();
                for p in t.iter() {
                    remove_any(p);
                }
                std::process::exit(128 + sig);
            }
        })
        .context("starting the signal thread")?;
    Ok(())
}

/// Swaps the two paths at once (`renameat2(RENAME_EXCHANGE)`); `false` where the file system
/// or kernel has no exchange.
fn exchange(a: &Path, b: &Path) -> std::io::Result<bool> {
    use std::os::unix::ffi::OsStrExt;
    let ca = std::ffi::CString::new(a.as_os_str().as_bytes())?;
    let cb = std::ffi::CString::new(b.as_os_str().as_bytes())?;
    // SAFETY: two valid NUL-terminated paths; renameat2 reads them and touches no memory of ours.
    let r = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if r == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    match e.raw_os_error() {
        Some(libc::EINVAL) | Some(libc::ENOSYS) | Some(libc::EOPNOTSUPP) => Ok(false),
        _ => Err(e),
    }
}

/// A set of output files built in a temporary folder beside the output directory and swapped in
/// whole by [`OutputSet::commit`] (module doc). Dropped without a commit, it leaves nothing.
#[derive(Debug)]
pub struct OutputSet {
    out: PathBuf,
    shown: PathBuf,
    tmp: TempGuard,
}

/// Checks, before the work, that the directory `out` (given with `flag`) can receive a set of
/// the files `names` (the only entries an existing `out` may hold): nothing is created.
pub fn check_set(out: &Path, flag: &str, names: &[&str]) -> Result<PathBuf> {
    if out.as_os_str().is_empty() {
        bail!("{flag}: empty path");
    }
    let real = follow_links(out).with_context(|| format!("{flag} {}", out.display()))?;
    match std::fs::metadata(&real) {
        Ok(m) if !m.is_dir() => bail!("{flag} {}: exists and is not a directory", out.display()),
        Ok(m) => {
            if is_input(&m) {
                bail!("{flag} {}: is one of this run's inputs", out.display());
            }
            let mut foreign = Vec::new();
            for e in std::fs::read_dir(&real)
                .with_context(|| format!("{flag} {}: cannot list it", out.display()))?
            {
                let e = e.with_context(|| format!("{flag} {}: cannot list it", out.display()))?;
                let n = e.file_name().to_string_lossy().into_owned();
                if !names.contains(&n.as_str()) {
                    foreign.push(n);
                }
            }
            if !foreign.is_empty() {
                foreign.sort();
                let more = if foreign.len() > 5 { ", ..." } else { "" };
                foreign.truncate(5);
                bail!(
                    "{flag} {}: holds {}{more}, which this command does not write; the whole \
                     directory is replaced, so give a new or empty one",
                    out.display(),
                    foreign.join(", ")
                );
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => bail!("{flag} {}: {e}", out.display()),
    }
    // Missing parents are created by `OutputSet::begin` (as `mkdir -p`); the nearest one that
    // exists must be a directory that takes new entries.
    let mut dir = parent_of(&real);
    while !dir.exists() {
        match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => dir = p,
            _ => break,
        }
    }
    if !dir.is_dir() {
        bail!(
            "{flag} {}: {} is not a directory",
            out.display(),
            dir.display()
        );
    }
    probe_dir(dir, flag, out)?;
    Ok(real)
}

impl OutputSet {
    /// Checks `out` ([`check_set`]) and creates the temporary folder beside it.
    pub fn begin(out: &Path, flag: &str, names: &[&str]) -> Result<Self> {
        let real = check_set(out, flag, names)?;
        let parent = parent_of(&real);
        std::fs::create_dir_all(parent)
            .with_context(|| format!("{flag} {}: creating {}", out.display(), parent.display()))?;
        let tmp = TempGuard::new(temp_beside(&real));
        std::fs::create_dir(tmp.path()).with_context(|| {
            format!(
                "{flag} {}: creating {}",
                out.display(),
                tmp.path().display()
            )
        })?;
        Ok(Self {
            out: real,
            shown: out.to_path_buf(),
            tmp,
        })
    }

    /// The folder the files are written into.
    pub fn dir(&self) -> &Path {
        self.tmp.path()
    }

    /// `dir()/name`.
    pub fn path(&self, name: &str) -> PathBuf {
        self.tmp.path().join(name)
    }

    /// Swaps the set in at once and removes the previous one.
    pub fn commit(self) -> Result<()> {
        let ctx = || format!("replacing {}", self.shown.display());
        // Registered before the lock is taken: where the previous set goes when it cannot be
        // exchanged.
        let aside = TempGuard::new(temp_beside(&self.out));
        let mut tmp = self.tmp;
        let t = temps();
        if self.out.is_dir() {
            if exchange(tmp.path(), &self.out).with_context(ctx)? {
                // The previous set is at the temporary name now: `tmp`'s drop removes it.
                drop(t);
                return Ok(());
            }
            std::fs::rename(&self.out, aside.path()).with_context(ctx)?;
            if let Err(e) = std::fs::rename(tmp.path(), &self.out) {
                let _ = std::fs::rename(aside.path(), &self.out);
                return Err(anyhow::Error::new(e).context(ctx()));
            }
        } else {
            std::fs::rename(tmp.path(), &self.out).with_context(ctx)?;
        }
        tmp.armed = false;
        drop(t);
        // `tmp` is gone (renamed); `aside`'s drop removes the previous set, if there was one.
        let mut t = temps();
        t.retain(|p| p != tmp.path());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("eepnet-output-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn links_are_followed_and_inputs_refused() {
        let d = tmpdir("links");
        let target = d.join("target.txt");
        std::fs::write(&target, b"old").unwrap();
        let link = d.join("link.txt");
        std::os::unix::fs::symlink("target.txt", &link).unwrap();
        write(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(&target).unwrap(), b"new");
        // A dangling link creates its target.
        let dangling = d.join("dangling");
        std::os::unix::fs::symlink("made.txt", &dangling).unwrap();
        write(&dangling, b"x").unwrap();
        assert_eq!(std::fs::read(d.join("made.txt")).unwrap(), b"x");
        // An input, also through a hard link, is refused and left as it was.
        let input = d.join("input.txt");
        std::fs::write(&input, b"data").unwrap();
        note_input(&input);
        let hard = d.join("hard.txt");
        std::fs::hard_link(&input, &hard).unwrap();
        for p in [&input, &hard] {
            let e = write(p, b"oops").unwrap_err().to_string();
            assert!(e.contains("one of this run's inputs"), "{e}");
            assert!(check_file(p, "--json").is_err());
        }
        assert_eq!(std::fs::read(&input).unwrap(), b"data");
        // No temporary file is left.
        let left: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".partial"))
            .collect();
        assert!(left.is_empty(), "{left:?}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn dev_null_is_written_through() {
        let p = Path::new("/dev/null");
        if !p.exists() {
            return;
        }
        assert_eq!(resolve(p, "x").unwrap(), Target::Through(p.into()));
        write(p, b"nothing").unwrap();
        use std::os::unix::fs::FileTypeExt;
        assert!(std::fs::metadata(p).unwrap().file_type().is_char_device());
    }

    #[test]
    fn sets_swap_whole_and_refuse_foreign_directories() {
        let d = tmpdir("sets");
        let out = d.join("out");
        let s = OutputSet::begin(&out, "--out", &["a", "b"]).unwrap();
        std::fs::write(s.path("a"), b"1").unwrap();
        std::fs::write(s.path("b"), b"1").unwrap();
        s.commit().unwrap();
        assert_eq!(std::fs::read(out.join("a")).unwrap(), b"1");
        // A second set replaces the first whole: `b` is gone.
        let s = OutputSet::begin(&out, "--out", &["a", "b"]).unwrap();
        std::fs::write(s.path("a"), b"2").unwrap();
        s.commit().unwrap();
        assert_eq!(std::fs::read(out.join("a")).unwrap(), b"2");
        assert!(!out.join("b").exists());
        // A set dropped without a commit leaves the previous one and no temporary folder.
        let s = OutputSet::begin(&out, "--out", &["a", "b"]).unwrap();
        std::fs::write(s.path("a"), b"3").unwrap();
        drop(s);
        assert_eq!(std::fs::read(out.join("a")).unwrap(), b"2");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        // A directory with files of its own is not replaced.
        std::fs::write(out.join("thesis.tex"), b"mine").unwrap();
        let e = OutputSet::begin(&out, "--out", &["a", "b"])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("thesis.tex") && e.contains("new or empty"),
            "{e}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
