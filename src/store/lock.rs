//! One writer per output folder: `troupe run` (CLI or GUI) holds `<out>/.lock` while it computes.
//! The lock names its holder (pid, the process's start time, host, since when), so a second run can
//! say who it waits for, and a lock left by a killed process is recognised as stale (no process
//! with that pid and start time) and taken over.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

pub const LOCK_FILE: &str = ".lock";

/// Held while alive; the lock file goes on drop.
#[derive(Debug)]
pub struct OutputLock {
    path: PathBuf,
    token: String,
    /// This process held the lock already (the CLI takes it before detection, the pipeline again):
    /// the outer guard releases it.
    nested: bool,
}

/// Who holds a lock.
#[derive(Debug, Clone, PartialEq)]
pub struct Holder {
    pub pid: u32,
    /// The holder's start time in clock ticks since boot (`/proc/<pid>/stat` field 22): a pid reused
    /// by another process does not keep a dead run's lock.
    pub start: Option<u64>,
    pub host: String,
    pub since: u64,
    pub command: String,
}

impl Holder {
    fn me(command: &str) -> Holder {
        let pid = std::process::id();
        Holder {
            pid,
            start: process_start(pid),
            host: hostname(),
            since: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
            command: command.replace('\n', " "),
        }
    }

    fn encode(&self) -> String {
        format!(
            "pid={}\nstart={}\nhost={}\nsince={}\ncommand={}\n",
            self.pid,
            self.start.map(|s| s.to_string()).unwrap_or_default(),
            self.host,
            self.since,
            self.command
        )
    }

    fn decode(text: &str) -> Option<Holder> {
        let field = |k: &str| text.lines().find_map(|l| l.strip_prefix(k)?.strip_prefix('=').map(str::to_string));
        Some(Holder {
            pid: field("pid")?.parse().ok()?,
            start: field("start").and_then(|s| s.parse().ok()),
            host: field("host").unwrap_or_default(),
            since: field("since").and_then(|s| s.parse().ok()).unwrap_or(0),
            command: field("command").unwrap_or_default(),
        })
    }

    /// Whether the holder still runs. Another host's lock cannot be checked: it counts as alive.
    pub fn alive(&self) -> bool {
        if self.host != hostname() {
            return true;
        }
        match process_start(self.pid) {
            None => !process_table_readable(), // no procfs: cannot tell, so do not steal
            Some(now) => self.start.is_none_or(|s| s == now),
        }
    }
}

/// Whether a process with this pid runs (true where it cannot be told: no procfs).
pub(super) fn process_running(pid: u32) -> bool {
    process_start(pid).is_some() || !process_table_readable()
}

fn process_table_readable() -> bool {
    Path::new("/proc/self/stat").exists()
}

impl std::fmt::Display for Holder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let age = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs().saturating_sub(self.since))
            .unwrap_or(0);
        write!(f, "pid {} on {} (`{}`, for {age} s)", self.pid, self.host, self.command)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{path}: the output folder is being computed by {holder}; wait for it (`--wait`), or stop that process")]
    Held { path: PathBuf, holder: Holder },
    #[error("{path}: cannot take the lock: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

impl OutputLock {
    /// Takes the lock of `dir`, or says who holds it. A stale lock (its process is gone) is replaced.
    pub fn acquire(dir: &Path, command: &str) -> Result<OutputLock, LockError> {
        let path = dir.join(LOCK_FILE);
        let io = |source| LockError::Io { path: path.clone(), source };
        std::fs::create_dir_all(dir).map_err(io)?;
        let me = Holder::me(command);
        let token = me.encode();
        // write the whole record first, then link it into place: the lock is never seen half-written
        let tmp = dir.join(format!(".lock.tmp-{}", me.pid));
        {
            let mut f = std::fs::File::create(&tmp).map_err(io)?;
            f.write_all(token.as_bytes()).and_then(|_| f.sync_all()).map_err(io)?;
        }
        let result = loop {
            match std::fs::hard_link(&tmp, &path) {
                Ok(()) => break Ok(OutputLock { path: path.clone(), token: token.clone(), nested: false }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let text = std::fs::read_to_string(&path).unwrap_or_default();
                    match Holder::decode(&text) {
                        Some(h) if h.pid == me.pid && h.start == me.start && h.host == me.host => {
                            break Ok(OutputLock { path: path.clone(), token: text, nested: true })
                        }
                        Some(h) if h.alive() => break Err(LockError::Held { path: path.clone(), holder: h }),
                        // stale (or unreadable, from a crash mid-write of an older version): move it
                        // aside under our pid, so that two takers cannot both remove it
                        _ => {
                            let aside = dir.join(format!(".lock.stale-{}", me.pid));
                            if std::fs::rename(&path, &aside).is_ok() {
                                let _ = std::fs::remove_file(&aside);
                            }
                        }
                    }
                }
                Err(e) => break Err(io(e)),
            }
        };
        let _ = std::fs::remove_file(&tmp);
        result
    }

    /// As [`acquire`](Self::acquire), waiting while another live process holds it; `on_wait` is told
    /// who, once.
    pub fn acquire_waiting(
        dir: &Path,
        command: &str,
        timeout: Option<Duration>,
        cancel: &dyn Fn() -> bool,
        on_wait: &mut dyn FnMut(&Holder),
    ) -> Result<OutputLock, LockError> {
        let start = Instant::now();
        let mut told = false;
        loop {
            match Self::acquire(dir, command) {
                Err(LockError::Held { holder, .. }) if !cancel() && timeout.is_none_or(|t| start.elapsed() < t) => {
                    if !told {
                        on_wait(&holder);
                        told = true;
                    }
                    std::thread::sleep(Duration::from_millis(200));
                }
                other => return other,
            }
        }
    }
}

impl Drop for OutputLock {
    fn drop(&mut self) {
        // only our own lock goes (a stale-lock taker may have replaced it if we were presumed dead)
        if !self.nested && std::fs::read_to_string(&self.path).is_ok_and(|t| t == self.token) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

fn process_start(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // the command name (field 2) may hold spaces and parentheses: fields count from the last ')'
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(19)?.parse().ok()
}

fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|h| h.trim().to_string())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_taker_is_refused_with_the_holder_and_a_dead_holder_is_stale() {
        let d = tempfile::tempdir().unwrap();
        let first = OutputLock::acquire(d.path(), "troupe run a").unwrap();
        // the same process may take it again (the CLI before detection, then the pipeline)
        drop(OutputLock::acquire(d.path(), "troupe run a, pipeline").unwrap());
        assert!(d.path().join(LOCK_FILE).exists(), "the inner guard leaves the outer one's lock");
        drop(first);
        assert!(!d.path().join(LOCK_FILE).exists(), "the lock goes with its holder");
        // held by another live process (pid 1 always runs)
        let other =
            Holder { pid: 1, start: process_start(1), host: hostname(), since: 0, command: "troupe run b".into() };
        std::fs::write(d.path().join(LOCK_FILE), other.encode()).unwrap();
        let e = OutputLock::acquire(d.path(), "troupe run a").unwrap_err().to_string();
        assert!(e.contains("pid 1 ") && e.contains("troupe run b") && e.contains("--wait"), "{e}");
        std::fs::remove_file(d.path().join(LOCK_FILE)).unwrap();
        // a lock left by a process that no longer runs (pid 2^22 + 1 is above Linux's pid_max)
        let dead = Holder { pid: 4_194_305, start: Some(1), host: hostname(), since: 0, command: "killed".into() };
        std::fs::write(d.path().join(LOCK_FILE), dead.encode()).unwrap();
        assert!(!dead.alive());
        let taken = OutputLock::acquire(d.path(), "troupe run c").unwrap();
        assert!(std::fs::read_to_string(d.path().join(LOCK_FILE)).unwrap().contains("troupe run c"));
        drop(taken);
        // a torn lock file (no pid) is stale too
        std::fs::write(d.path().join(LOCK_FILE), "pi").unwrap();
        OutputLock::acquire(d.path(), "troupe run d").unwrap();
        let names: Vec<_> = std::fs::read_dir(d.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert!(names.is_empty(), "no temp or stale files left: {names:?}");
    }

    #[test]
    fn waiting_ends_when_the_holder_lets_go() {
        let d = tempfile::tempdir().unwrap();
        let other = Holder { pid: 1, start: process_start(1), host: hostname(), since: 0, command: "first".into() };
        std::fs::write(d.path().join(LOCK_FILE), other.encode()).unwrap();
        let dir = d.path().to_path_buf();
        let t = std::thread::spawn(move || {
            let mut waited = None;
            let l = OutputLock::acquire_waiting(&dir, "second", Some(Duration::from_secs(20)), &|| false, &mut |h| {
                waited = Some(h.command.clone())
            });
            (l.is_ok(), waited)
        });
        std::thread::sleep(Duration::from_millis(600));
        std::fs::remove_file(d.path().join(LOCK_FILE)).unwrap();
        let (ok, waited) = t.join().unwrap();
        assert!(ok);
        assert_eq!(waited.as_deref(), Some("first"));
    }
}
