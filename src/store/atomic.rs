use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::Path;

/// A full disk, simulated for tests: while set, every write through this module to a path ending
/// with the suffix writes half its bytes and then fails with ENOSPC, as `write(2)` would.
static FULL_DISK: std::sync::Mutex<Option<String>> = std::sync::Mutex::new(None);

#[doc(hidden)]
pub fn simulate_full_disk(path_suffix: Option<&str>) {
    *FULL_DISK.lock().unwrap_or_else(|e| e.into_inner()) = path_suffix.map(str::to_string);
}

fn write_all_or_full(f: &mut File, path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let full = FULL_DISK.lock().unwrap_or_else(|e| e.into_inner()).clone();
    if full.is_some_and(|s| path.to_string_lossy().ends_with(&s)) {
        f.write_all(&bytes[..bytes.len() / 2])?;
        return Err(std::io::Error::from_raw_os_error(28));
    }
    f.write_all(bytes)
}

/// Writes a file so that a crash leaves either the old content or the new, never a torn file:
/// write a temp file beside it, fsync it, rename over the target, fsync the folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)?;
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("artifact");
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = File::create(&tmp)?;
        write_all_or_full(&mut f, path, bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        // make the rename itself durable
        File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Appends one line to a log and fsyncs it (the edit log is append-only: history is never rewritten).
pub fn append_line(path: &Path, line: &str) -> std::io::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let mut f = OpenOptions::new().create(true).read(true).append(true).open(path)?;
    drop_torn_tail(&mut f)?;
    let mut buf = line.trim_end_matches('\n').to_string();
    buf.push('\n');
    write_all_or_full(&mut f, path, buf.as_bytes())?;
    f.sync_all()
}

/// A crash mid-append leaves a last line without its newline: cut it off before appending, or the
/// next line would be glued to it.
fn drop_torn_tail(f: &mut File) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom};
    let len = f.metadata()?.len();
    if len == 0 {
        return Ok(());
    }
    // look back in chunks for the last newline
    let mut end = len;
    let mut last = [0u8; 1];
    f.seek(SeekFrom::Start(len - 1))?;
    f.read_exact(&mut last)?;
    if last[0] == b'\n' {
        return Ok(());
    }
    let mut buf = vec![0u8; 4096];
    while end > 0 {
        let start = end.saturating_sub(buf.len() as u64);
        let n = (end - start) as usize;
        f.seek(SeekFrom::Start(start))?;
        f.read_exact(&mut buf[..n])?;
        if let Some(i) = buf[..n].iter().rposition(|&b| b == b'\n') {
            return f.set_len(start + i as u64 + 1);
        }
        end = start;
    }
    f.set_len(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_whole_and_leaves_no_temp() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a").join("x.csv");
        write_atomic(&p, b"old").unwrap();
        write_atomic(&p, b"new content").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new content");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn append_keeps_history() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("edits.jsonl");
        append_line(&p, "{\"a\":1}").unwrap();
        append_line(&p, "{\"b\":2}\n").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "{\"a\":1}\n{\"b\":2}\n");
        // a crash mid-append: the torn line goes, the next line stands on its own
        std::fs::write(&p, "{\"a\":1}\n{\"b\":").unwrap();
        append_line(&p, "{\"c\":3}").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "{\"a\":1}\n{\"c\":3}\n");
    }
}
