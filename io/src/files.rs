//! Files on a file system someone else controls: what every reader and writer of this crate goes
//! through, so that no input hangs or exhausts the machine and no output is left half-written.
//!
//! - **Reading** ([`read_capped`], [`read_text_capped`]): only regular files are opened (the
//!   check is on `metadata()`, before `open`, so a FIFO never blocks and a link to `/dev/zero`
//!   is refused), the size is checked against a cap before reading, and the read itself is
//!   bounded by the cap (`take`), in case the file grows meanwhile. A path that is not there is
//!   told apart from a dangling symbolic link, a link loop and a directory ([`describe_path`]).
//! - **Frame ids** ([`check_frame_id`]): one check for every command; an id is one or two
//!   names (`000000`, `XX/000000`), none empty, `.` or `..`, with no backslash or NUL.
//! - **Writing** ([`write_atomic`]): through [`crate::output`], the one output writer
//!   (atomic for regular files, written through for devices, FIFOs and `-`, links followed,
//!   the run's inputs refused, nothing left behind on a signal). Every file read here is noted
//!   as one of the run's inputs. [`check_output_file`] and [`check_output_dir`] check that an
//!   output can be written *before* the work that produces it.

use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

/// Largest calibration or JSON text read (1 MiB; KITTI's are about 1 kB).
pub const MAX_TEXT_BYTES: u64 = 1 << 20;
/// Largest image file read (256 MiB; a 1920 x 1200 PNG is about 3 MB).
pub const MAX_IMAGE_BYTES: u64 = 256 << 20;
/// Largest image side decoded, pixels (the decoder refuses larger headers before allocating).
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// Largest ONNX model read (4 GiB: the paper's 43 M-parameter config is about 170 MB).
pub const MAX_MODEL_BYTES: u64 = 4 << 30;

/// Why `path` cannot be read as a file, in words: not there, a dangling symbolic link, a link
/// loop, a directory, or a FIFO, socket or device. `None` when it is a regular file.
pub fn describe_path(path: &Path) -> Option<String> {
    let p = path.display();
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => None,
        Ok(m) if m.is_dir() => Some(format!("{p}: is a directory, not a file")),
        Ok(_) => Some(format!(
            "{p}: not a regular file (a FIFO, socket or device); only regular files are read"
        )),
        Err(e) => Some(match std::fs::symlink_metadata(path) {
            Err(_) if e.kind() == std::io::ErrorKind::NotFound => format!("{p}: no such file"),
            Ok(l) if l.file_type().is_symlink() => match std::fs::read_link(path) {
                Ok(t) if e.kind() == std::io::ErrorKind::NotFound => format!(
                    "{p}: a symbolic link to {}, which does not exist",
                    t.display()
                ),
                _ => format!("{p}: a symbolic link that cannot be followed ({e})"),
            },
            _ => format!("{p}: {e}"),
        }),
    }
}

/// True when `path` names nothing at all (not even a dangling link).
pub fn is_absent(path: &Path) -> bool {
    matches!(std::fs::symlink_metadata(path), Err(e) if e.kind() == std::io::ErrorKind::NotFound)
}

/// Reads the regular file `path`, at most `cap` bytes; `what` names the kind of file in the
/// error ("sweep", "calibration", ...). Errors name the file.
pub fn read_capped(path: &Path, cap: u64, what: &str) -> Result<Vec<u8>> {
    if let Some(why) = describe_path(path) {
        bail!("{why}");
    }
    let len = std::fs::metadata(path)
        .with_context(|| format!("{}: cannot read", path.display()))?
        .len();
    if len > cap {
        bail!(
            "{}: {len} bytes, more than the {cap} a {what} file may have",
            path.display()
        );
    }
    let f = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
    crate::output::note_input(path);
    let mut bytes = Vec::with_capacity(len as usize);
    f.take(cap + 1)
        .read_to_end(&mut bytes)
        .with_context(|| format!("reading {}", path.display()))?;
    if bytes.len() as u64 > cap {
        bail!(
            "{}: grew past the {cap} bytes a {what} file may have while being read",
            path.display()
        );
    }
    Ok(bytes)
}

/// [`read_capped`], as UTF-8 text.
pub fn read_text_capped(path: &Path, cap: u64, what: &str) -> Result<String> {
    String::from_utf8(read_capped(path, cap, what)?)
        .map_err(|_| anyhow::anyhow!("{}: not UTF-8 text (not a {what} file?)", path.display()))
}

/// Refuses a frame id that could name a file outside its dataset: each of its at most
/// `max_parts` `/`-separated names must be non-empty, not `.` or `..`, without `\` or NUL, and
/// at most 255 bytes.
pub fn check_frame_id(id: &str, max_parts: usize) -> Result<()> {
    let parts: Vec<&str> = id.split('/').collect();
    let bad = |why: &str| -> Result<()> { bail!("frame id {id:?}: {why}") };
    if id.is_empty() {
        return bad("empty");
    }
    if parts.len() > max_parts {
        return bad(if max_parts == 1 {
            "a frame id of this layout is a file name, without '/'"
        } else {
            "more than one '/'"
        });
    }
    for p in parts {
        if p.is_empty() || p == "." || p == ".." {
            return bad("an empty, '.' or '..' part would leave the dataset");
        }
        if p.contains(['\\', '\0']) {
            return bad("contains '\\' or NUL");
        }
        if p.len() > 255 {
            return bad("a part longer than 255 bytes");
        }
    }
    Ok(())
}

/// A temporary name beside `path` ([`crate::output::temp_beside`]).
pub fn temp_beside(path: &Path) -> PathBuf {
    crate::output::temp_beside(path)
}

/// Writes `bytes` to `path` through the output writer ([`crate::output::write`]): a
/// regular file atomically (complete or absent), a device, FIFO or `-` written through, a link
/// followed, one of the run's inputs refused. Errors name `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    crate::output::write(path, bytes)
}

fn probe_dir(dir: &Path, flag: &str, target: &Path) -> Result<()> {
    let probe = crate::output::TempGuard::new(temp_beside(&dir.join("probe")));
    match std::fs::File::create(probe.path()) {
        Ok(_) => Ok(()),
        Err(e) => bail!(
            "{flag} {}: cannot write into {} ({e})",
            target.display(),
            dir.display()
        ),
    }
}

/// Checks, before the work, that the output `path` (given with `flag`) can be written
/// ([`crate::output::check_file`]).
pub fn check_output_file(path: &Path, flag: &str) -> Result<()> {
    crate::output::check_file(path, flag)
}

/// Checks, before the work, that the directory `dir` (given with `flag`) exists or can be
/// created, and takes a new file. Creates it.
pub fn check_output_dir(dir: &Path, flag: &str) -> Result<()> {
    if dir.as_os_str().is_empty() {
        bail!("{flag}: empty path");
    }
    if dir.exists() && !dir.is_dir() {
        bail!("{flag} {}: exists and is not a directory", dir.display());
    }
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{flag} {}: cannot create the directory", dir.display()))?;
    probe_dir(dir, flag, dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_ids() {
        assert!(check_frame_id("000000", 1).is_ok());
        assert!(check_frame_id("00/000000", 2).is_ok());
        for bad in [
            "",
            "..",
            ".",
            "../000000",
            "a/../b",
            "a\\b",
            "a//b",
            "/etc",
            "00/",
            "a\0",
        ] {
            assert!(check_frame_id(bad, 2).is_err(), "{bad:?}");
        }
        assert!(check_frame_id("00/000000", 1).is_err());
    }

    #[test]
    fn atomic_write_and_caps() {
        let d = std::env::temp_dir().join(format!("eepnet-files-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let f = d.join("x.bin");
        write_atomic(&f, b"hello").unwrap();
        assert_eq!(read_capped(&f, 5, "test").unwrap(), b"hello");
        let e = read_capped(&f, 4, "test").unwrap_err().to_string();
        assert!(e.contains("5 bytes, more than the 4"), "{e}");
        assert!(describe_path(&d).unwrap().contains("is a directory"));
        // Writing into a directory that is not there fails and leaves nothing.
        assert!(write_atomic(&d.join("no/such/x"), b"1").is_err());
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
