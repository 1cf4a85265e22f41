//! Real-time scheduling of the loop's thread: `SCHED_FIFO` at a priority, one
//! CPU, and the process's memory locked (no page fault in a step), each asked
//! for explicitly and each refusal said in what it needs.

use crate::error::{RealtimeError, Result};

/// What `--realtime` asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Scheduling {
    /// `SCHED_FIFO` priority, 1 (lowest) to 99.
    pub priority: i32,
    /// The CPU the loop's thread runs on (None: any).
    pub cpu: Option<usize>,
}

/// The last OS error: its number and its words (without std's " (os error N)").
fn errno_text() -> (i32, String) {
    let e = std::io::Error::last_os_error();
    let text = e.to_string();
    (e.raw_os_error().unwrap_or(0), text.split(" (os error").next().unwrap_or(&text).to_string())
}

/// Locks the process's memory now and (where the limit allows) as it grows, before the loop starts.
pub fn lock_memory() -> Result<()> {
    let mut limit = libc::rlimit { rlim_cur: 0, rlim_max: 0 };
    // SAFETY: getrlimit writes the struct it is given.
    let unlimited = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut limit) } == 0
        && limit.rlim_cur == libc::RLIM_INFINITY;
    // Future allocations too only without a limit: under one, a locked process's next allocation beyond it
    // would fail (the interpreter's, not just the loop's).
    let flags = if unlimited { libc::MCL_CURRENT | libc::MCL_FUTURE } else { libc::MCL_CURRENT };
    // SAFETY: mlockall takes flags only.
    if unsafe { libc::mlockall(flags) } != 0 {
        let (code, text) = errno_text();
        return Err(RealtimeError::Scheduling(match code {
            libc::EPERM | libc::ENOMEM => format!(
                "--realtime: cannot lock the memory ({text}): it needs CAP_IPC_LOCK or a memlock limit (ulimit -l) \
                 above the process's size; raise it, or leave --realtime out"),
            _ => format!("--realtime: cannot lock the memory: {text}"),
        }));
    }
    Ok(())
}

/// Puts the calling thread under `scheduling`.
pub fn apply(scheduling: &Scheduling) -> Result<()> {
    if let Some(cpu) = scheduling.cpu {
        // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET stays inside it for cpu < CPU_SETSIZE.
        let ok = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if cpu >= libc::CPU_SETSIZE as usize {
                false
            } else {
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
            }
        };
        if !ok {
            let (_, text) = errno_text();
            return Err(RealtimeError::Scheduling(format!(
                "--cpu {cpu}: the loop cannot run there ({text}); give a CPU this process may use (see `nproc`, \
                 `taskset -p $$`)")));
        }
    }
    let param = libc::sched_param { sched_priority: scheduling.priority };
    // SAFETY: pthread_self is the calling thread; the parameter outlives the call.
    let code = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if code != 0 {
        let text = std::io::Error::from_raw_os_error(code).to_string();
        let text = text.split(" (os error").next().unwrap_or(&text).to_string();
        return Err(RealtimeError::Scheduling(if code == libc::EPERM {
            format!("--realtime: SCHED_FIFO at priority {} refused ({text}): it needs CAP_SYS_NICE or an rtprio \
                     limit of at least {} (ulimit -r, /etc/security/limits.conf); grant it, or leave --realtime out",
                    scheduling.priority, scheduling.priority)
        } else {
            format!("--realtime: SCHED_FIFO at priority {} refused: {text}", scheduling.priority)
        }));
    }
    Ok(())
}

/// The calling thread's policy and priority, as the status shows them (`SCHED_FIFO 50`, `SCHED_OTHER`).
pub fn describe() -> String {
    let mut policy = 0;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: both are written by the call.
    if unsafe { libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut param) } != 0 {
        return "unknown".into();
    }
    match policy {
        libc::SCHED_FIFO => format!("SCHED_FIFO {}", param.sched_priority),
        libc::SCHED_RR => format!("SCHED_RR {}", param.sched_priority),
        _ => "SCHED_OTHER".into(),
    }
}
