//! Output helpers: everything is written to a temporary file next to the target and renamed, so an
//! interrupted or failed run never leaves a half-written file that could be mistaken for a result.
//! Only regular files (or nothing) are ever replaced: a target that is a device, a FIFO, a socket
//! or a directory is refused, so `--out /dev/null` cannot replace the device node by a file.

use std::fs;
use std::io::{self, BufWriter, Write};
use std::path::Path;

/// Refuse an output file target that exists and is not a regular file (symbolic links are
/// followed: a link to a regular file is fine). A missing target is fine.
pub fn check_file_target(path: &Path) -> io::Result<()> {
    match fs::metadata(path) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(m) => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("exists and is not a regular file ({}); only regular files are replaced", file_type_name(&m)),
        )),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// Refuse an output directory target that exists and is not a directory.
pub fn check_dir_target(path: &Path) -> io::Result<()> {
    match fs::metadata(path) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(m) => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("exists and is not a directory ({})", file_type_name(&m)),
        )),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
    }
}

/// "character device", "FIFO", ... for messages.
pub fn file_type_name(m: &fs::Metadata) -> &'static str {
    let t = m.file_type();
    if t.is_file() {
        return "a regular file";
    }
    if t.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    "not a regular file"
}

/// Write `path` atomically: `write` fills a buffered temporary file `.NAME.tmp-PID` beside it,
/// which is flushed, synced and renamed over `path` only if `write` succeeds. Refuses a target
/// that is not a regular file ([`check_file_target`]); removes the temporary files of `path`
/// that killed processes left behind ([`remove_dead_temporaries`]).
pub fn atomic_write<F>(path: &Path, write: F) -> io::Result<()>
where
    F: FnOnce(&mut dyn Write) -> io::Result<()>,
{
    check_file_target(path)?;
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    fs::create_dir_all(dir)?;
    let name = path.file_name().ok_or_else(|| io::Error::other("output path has no file name"))?;
    let name = name.to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let file = fs::File::create(&tmp)?;
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        // Checked again: the target may have been replaced while the file was written.
        check_file_target(path)?;
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    } else {
        remove_dead_temporaries(dir, Some(name.as_ref()));
    }
    result
}

/// Atomically write a JSON value, pretty-printed.
pub fn write_json(path: &Path, value: &serde_json::Value) -> io::Result<()> {
    atomic_write(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value).map_err(io::Error::other)?;
        writeln!(w)
    })
}

/// The PID in a temporary name `.NAME.tmp-PID` (or a staging directory `.staging-PID`), and NAME.
pub fn temporary_owner(file_name: &str) -> Option<(&str, u32)> {
    let rest = file_name.strip_prefix('.')?;
    let (name, pid) = rest.rsplit_once(".tmp-").or_else(|| rest.strip_prefix("staging-").map(|p| ("", p)))?;
    if pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((name, pid.parse().ok()?))
}

/// Whether process `pid` is alive (Linux: /proc/PID exists; elsewhere every PID counts as alive,
/// so nothing is removed).
fn alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        pid == std::process::id() || Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

/// Remove, in `dir`, the temporary files (`.NAME.tmp-PID`, of `name` only if given) and staging
/// directories (`.staging-PID`, only when `name` is None) whose process is no longer running: a
/// killed run's leftovers. Errors are ignored (a leftover is untidy, not wrong).
pub fn remove_dead_temporaries(dir: &Path, name: Option<&str>) {
    let Ok(entries) = fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let file_name = e.file_name();
        let Some((owner, pid)) = file_name.to_str().and_then(temporary_owner) else { continue };
        let staging = owner.is_empty();
        if name.is_some_and(|n| staging || n != owner) || alive(pid) {
            continue;
        }
        let p = e.path();
        let _ = if staging { fs::remove_dir_all(&p) } else { fs::remove_file(&p) };
    }
}
