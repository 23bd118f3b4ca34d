//! One live sweep per output folder (per shard for `--shard`). Two sweeps into one folder used
//! to clear each other's case folders; now the second refuses at once and deletes nothing.
//!
//! A sweep holds `sweep.lock` (or `sweep-shard-I-of-N.lock`) in its folder: JSON with the pid,
//! the host, the process start time (Linux `/proc/<pid>/stat`, so a reused pid is not taken
//! for the holder) and a heartbeat, the file's modification time, refreshed every
//! [`HEARTBEAT`]. A lock is stale, and is taken over, when its process is gone (same host), or,
//! from another host (a shared cluster folder, where the pid cannot be asked), when its
//! heartbeat is older than [`STALE_AFTER`]. The lock is removed when the sweep ends.
//!
//! Conflicts: a whole sweep conflicts with any live lock; a shard with a live whole sweep, with
//! the same shard, and with shards of another count N (their cases overlap). Shards I/N with
//! the same N and different I share a folder, as designed.

use super::spec::Shard;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// How often a holder refreshes its lock's modification time.
pub const HEARTBEAT: Duration = Duration::from_secs(30);
/// A lock from another host whose heartbeat is older than this is stale.
pub const STALE_AFTER: Duration = Duration::from_secs(300);

/// The folder is held by a live sweep.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct SweepLocked {
    pub path: PathBuf,
    pub message: String,
}

/// What a lock file holds.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LockInfo {
    pub pid: u32,
    pub host: String,
    /// Start time of the process in clock ticks since boot (Linux), against pid reuse.
    pub start_ticks: Option<u64>,
    /// Seconds since the Unix epoch when the sweep started.
    pub started: u64,
    /// "I/N", or None for a whole sweep.
    pub shard: Option<String>,
}

impl LockInfo {
    /// This process.
    pub fn current(shard: Option<Shard>) -> Self {
        let pid = std::process::id();
        LockInfo {
            pid,
            host: hostname(),
            start_ticks: process_start_ticks(pid),
            started: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
            shard: shard.map(|s| format!("{}/{}", s.index, s.count)),
        }
    }
}

/// A held lock; dropping it removes the file.
pub struct SweepLock {
    path: PathBuf,
    stop: Arc<AtomicBool>,
    heartbeat: Option<std::thread::JoinHandle<()>>,
}

impl Drop for SweepLock {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(h) = self.heartbeat.take() {
            h.thread().unpark();
            let _ = h.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The lock file of a shard (or of a whole sweep).
pub fn lock_path(out: &Path, shard: Option<Shard>) -> PathBuf {
    out.join(match shard {
        Some(s) => format!("sweep-shard-{}-of-{}.lock", s.index, s.count),
        None => "sweep.lock".into(),
    })
}

/// The shard a lock file name belongs to: Some(None) for `sweep.lock`, Some(Some(s)) for a
/// shard's, None for anything else.
fn lock_shard(name: &str) -> Option<Option<Shard>> {
    if name == "sweep.lock" {
        return Some(None);
    }
    let rest = name.strip_prefix("sweep-shard-")?.strip_suffix(".lock")?;
    let (i, n) = rest.split_once("-of-")?;
    Some(Some(Shard {
        index: i.parse().ok()?,
        count: n.parse().ok()?,
    }))
}

fn conflicts(mine: Option<Shard>, other: Option<Shard>) -> bool {
    match (mine, other) {
        (Some(a), Some(b)) => a.count != b.count || a.index == b.index,
        _ => true,
    }
}

/// Takes the lock of `out` for `shard`, or says which live sweep holds the folder.
pub fn acquire(out: &Path, shard: Option<Shard>) -> anyhow::Result<SweepLock> {
    let path = lock_path(out, shard);
    let me = LockInfo::current(shard);
    let text = serde_json::to_string_pretty(&me)? + "\n";
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&path)
    {
        Ok(mut f) => {
            use std::io::Write;
            f.write_all(text.as_bytes())
                .map_err(|e| crate::output::OutputError::io(&path, e))?;
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            if let Some(msg) = live_holder(&path) {
                return Err(SweepLocked { path, message: msg }.into());
            }
            // Stale: replace it atomically, then check that the replacement is ours (another
            // sweep may have taken over the same stale lock at the same moment).
            crate::output::atomic::write_atomic(&path, text.as_bytes())?;
            if read_info(&path).as_ref() != Some(&me) {
                return Err(SweepLocked {
                    path,
                    message: "another sweep took over this stale lock at the same moment".into(),
                }
                .into());
            }
        }
        Err(e) => return Err(crate::output::OutputError::io(&path, e).into()),
    }
    let stop = Arc::new(AtomicBool::new(false));
    let lock = SweepLock {
        path: path.clone(),
        stop: stop.clone(),
        heartbeat: Some(std::thread::spawn({
            let path = path.clone();
            move || {
                while !stop.load(Ordering::SeqCst) {
                    std::thread::park_timeout(HEARTBEAT);
                    if let Ok(f) = std::fs::File::options().append(true).open(&path) {
                        let _ = f.set_modified(SystemTime::now());
                    }
                }
            }
        })),
    };
    // Conflicting locks of other shards.
    for entry in std::fs::read_dir(out)
        .map_err(|e| crate::output::OutputError::io(out, e))?
        .flatten()
    {
        let other = entry.path();
        let Some(other_shard) = entry.file_name().to_str().and_then(lock_shard) else {
            continue;
        };
        if other == path || !conflicts(shard, other_shard) {
            continue;
        }
        if let Some(msg) = live_holder(&other) {
            return Err(SweepLocked {
                path: other,
                message: format!("{msg}; its cases overlap this sweep's"),
            }
            .into());
        }
    }
    Ok(lock)
}

/// The live sweep lock (of any shard) in `out`: a `run` must not write into a running sweep's
/// folder (`docs/case-format.md`; exit 2).
pub fn refuse_live_sweep(out: &Path) -> Result<(), SweepLocked> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Ok(()); // No folder yet: no lock.
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let is_lock = entry.file_name().to_str().and_then(lock_shard).is_some();
        if let Some(msg) = is_lock.then(|| live_holder(&path)).flatten() {
            return Err(SweepLocked {
                path,
                message: format!(
                    "{msg}: `run` does not write into a sweep's folder; choose another --out"
                ),
            });
        }
    }
    Ok(())
}

fn read_info(path: &Path) -> Option<LockInfo> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// Why the lock at `path` is live ("held by sweep pid 123 on host h since …"), or None when it
/// is stale.
fn live_holder(path: &Path) -> Option<String> {
    let age = std::fs::metadata(path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .unwrap_or(Duration::ZERO);
    let how_to = format!(
        "if no sweep runs there, delete {} and start again",
        path.display()
    );
    let Some(info) = read_info(path) else {
        // Being written, or foreign: honour it while it is fresh.
        return (age < STALE_AFTER).then(|| {
            format!(
                "an unreadable lock file, modified {} s ago; {how_to}",
                age.as_secs()
            )
        });
    };
    let holder = format!(
        "held by a sweep{} (pid {} on host {}, started at Unix time {})",
        info.shard
            .as_deref()
            .map_or(String::new(), |s| format!(" of shard {s}")),
        info.pid,
        info.host,
        info.started
    );
    if info.host == hostname() {
        let alive = process_alive(info.pid)
            && match (info.start_ticks, process_start_ticks(info.pid)) {
                (Some(a), Some(b)) => a == b,
                _ => true,
            };
        alive.then(|| format!("{holder}, which is still running"))
    } else {
        (age < STALE_AFTER).then(|| {
            format!(
                "{holder}, whose heartbeat is {} s old (stale after {} s); {how_to}",
                age.as_secs(),
                STALE_AFTER.as_secs()
            )
        })
    }
}

/// Whether process `pid` exists (kill with signal 0 delivers nothing; EPERM means it exists
/// but belongs to someone else).
pub fn process_alive(pid: u32) -> bool {
    let Ok(pid) = libc::pid_t::try_from(pid) else {
        return false;
    };
    if pid <= 0 {
        return false;
    }
    // SAFETY: kill with signal 0 only checks for the process; it has no memory effects.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Field 22 of /proc/<pid>/stat (start time in clock ticks), when readable.
fn process_start_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces.
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(19)?.parse().ok()
}

/// This machine's host name.
pub fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it (or
    // truncates, which the position search below handles).
    let r = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if r != 0 {
        return "unknown".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_lock(path: &Path, info: &LockInfo) {
        std::fs::write(path, serde_json::to_string(info).unwrap()).unwrap();
    }

    #[test]
    fn a_live_lock_refuses_and_a_stale_one_is_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        let held = acquire(dir.path(), None).unwrap();
        let e = acquire(dir.path(), None)
            .err()
            .expect("second sweep refused");
        let msg = format!("{e:#}");
        assert!(
            msg.contains("sweep.lock") && msg.contains(&std::process::id().to_string()),
            "{msg}"
        );
        // A shard conflicts with the whole sweep too.
        assert!(acquire(dir.path(), Some(Shard { index: 1, count: 2 })).is_err());
        drop(held);
        assert!(!dir.path().join("sweep.lock").exists(), "released on drop");

        // A dead pid on this host: a child that has exited.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        let mut info = LockInfo::current(None);
        info.pid = pid;
        info.start_ticks = None;
        write_lock(&dir.path().join("sweep.lock"), &info);
        let lock = acquire(dir.path(), None).expect("stale lock taken over");
        assert_eq!(
            read_info(&dir.path().join("sweep.lock")).unwrap().pid,
            std::process::id()
        );
        drop(lock);

        // Another host with a fresh heartbeat is live; the message says how to clear it.
        info.host = "elsewhere".into();
        write_lock(&dir.path().join("sweep.lock"), &info);
        let msg = format!("{:#}", acquire(dir.path(), None).err().unwrap());
        assert!(msg.contains("elsewhere") && msg.contains("delete"), "{msg}");
        // ... and stale once the heartbeat is older than STALE_AFTER.
        let f = std::fs::File::options()
            .append(true)
            .open(dir.path().join("sweep.lock"))
            .unwrap();
        f.set_modified(SystemTime::now() - STALE_AFTER - Duration::from_secs(1))
            .unwrap();
        drop(acquire(dir.path(), None).expect("stale foreign lock taken over"));
    }

    #[test]
    fn shards_of_one_count_share_a_folder() {
        let dir = tempfile::tempdir().unwrap();
        let s = |index, count| Some(Shard { index, count });
        let a = acquire(dir.path(), s(1, 2)).unwrap();
        let b = acquire(dir.path(), s(2, 2)).expect("shard 2/2 beside 1/2");
        assert!(
            acquire(dir.path(), s(1, 4)).is_err(),
            "another count overlaps"
        );
        assert!(acquire(dir.path(), None).is_err(), "a whole sweep overlaps");
        drop((a, b));
        assert_eq!(lock_shard("sweep-shard-3-of-8.lock"), Some(s(3, 8)));
        assert_eq!(lock_shard("notes.lock"), None);
    }
}
