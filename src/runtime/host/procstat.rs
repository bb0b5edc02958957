//! Readings of the kernel's per-CPU counters around a run (never inside it): `/proc/interrupts`,
//! `/proc/softirqs`, the steal column of `/proc/stat`, and a thread's `/proc/thread-self/schedstat`. Each
//! reader returns what it could read (an absent or unreadable file gives an empty answer, never an error:
//! containers and old kernels hide some of them).

use serde::Serialize;

/// Sum over all lines of a per-CPU table (`/proc/interrupts`, `/proc/softirqs`): the header names the
/// CPUs, each line after it has one count per CPU after its label.
pub fn per_cpu_table(text: &str) -> Vec<u64> {
    let mut lines = text.lines();
    let Some(header) = lines.next() else {
        return Vec::new();
    };
    let ncpu = header
        .split_whitespace()
        .filter(|w| w.starts_with("CPU"))
        .count();
    let mut sums = vec![0u64; ncpu];
    for line in lines {
        let mut words = line.split_whitespace();
        if words.next().is_none() {
            continue;
        }
        for (i, w) in words.take(ncpu).enumerate() {
            match w.parse::<u64>() {
                Ok(v) => sums[i] += v,
                Err(_) => break, // a line with fewer columns (ERR:, MIS:)
            }
        }
    }
    sums
}

/// Steal ticks of each CPU from `/proc/stat` (the 8th value of each `cpuN` line, in USER_HZ ticks).
pub fn steal_ticks(text: &str) -> Vec<u64> {
    let mut out = Vec::new();
    for line in text.lines() {
        let mut words = line.split_whitespace();
        let Some(label) = words.next() else { continue };
        let Some(id) = label.strip_prefix("cpu") else {
            continue;
        };
        let Ok(id) = id.parse::<usize>() else {
            continue; // the "cpu" total line
        };
        let steal = words.nth(7).and_then(|w| w.parse().ok()).unwrap_or(0);
        if out.len() <= id {
            out.resize(id + 1, 0);
        }
        out[id] = steal;
    }
    out
}

/// The kernel's clock ticks per second for `/proc/stat` (USER_HZ).
pub fn user_hz() -> u64 {
    // SAFETY: sysconf takes a constant and touches no memory of ours.
    let v = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if v > 0 {
        v as u64
    } else {
        100
    }
}

/// Per-CPU counters of the whole machine at one instant.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CpuCounters {
    /// Interrupts per CPU, all lines.
    pub interrupts: Vec<u64>,
    /// Softirqs per CPU, all kinds.
    pub softirqs: Vec<u64>,
    /// Steal per CPU, USER_HZ ticks.
    pub steal_ticks: Vec<u64>,
}

impl CpuCounters {
    /// Reads them now.
    pub fn read() -> CpuCounters {
        let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
        CpuCounters {
            interrupts: per_cpu_table(&read("/proc/interrupts")),
            softirqs: per_cpu_table(&read("/proc/softirqs")),
            steal_ticks: steal_ticks(&read("/proc/stat")),
        }
    }
}

/// A thread's scheduler statistics (`/proc/thread-self/schedstat`): time on the CPU, time runnable but
/// waiting on a run queue, and time slices.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SchedStat {
    /// Time on the CPU, ns.
    pub run_ns: u64,
    /// Time runnable but waiting for the CPU, ns.
    pub wait_ns: u64,
    /// Time slices run.
    pub slices: u64,
}

impl SchedStat {
    /// Parses `run wait slices`.
    pub fn parse(text: &str) -> Option<SchedStat> {
        let mut w = text.split_whitespace().map(|x| x.parse::<u64>().ok());
        Some(SchedStat {
            run_ns: w.next()??,
            wait_ns: w.next()??,
            slices: w.next()??,
        })
    }

    /// The calling thread's, if the kernel exposes it.
    pub fn thread() -> Option<SchedStat> {
        SchedStat::parse(&std::fs::read_to_string("/proc/thread-self/schedstat").ok()?)
    }
}

/// The noise one worker's CPU saw during a run, in the spirit of `rtla osnoise`: how long the worker ran,
/// how much of it was taken by gaps, the longest, the gaps by cause, and the kernel's counters for that CPU.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CpuNoise {
    /// The worker.
    pub worker: usize,
    /// Its core (null when pinning failed).
    pub core: Option<usize>,
    /// Wall time of its run, ns.
    pub runtime_ns: u64,
    /// Time lost to os and host gaps, ns.
    pub noise_ns: u64,
    /// `100 (1 - noise / runtime)`.
    pub cpu_available_pct: f64,
    /// The longest single os or host gap, ns.
    pub longest_gap_ns: u64,
    /// Its gaps by cause (`gaps_own`, `gaps_os`, `gaps_host` in the JSON).
    #[serde(flatten)]
    pub gaps: GapsByCause,
    /// Its thread's counters over the run.
    #[serde(flatten)]
    pub thread: ThreadCounters,
    /// Its core's counters over the run.
    #[serde(flatten)]
    pub cpu: CoreCounters,
}

/// A worker's gaps by cause (see [`crate::runtime::account::causes`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct GapsByCause {
    /// Gaps of the loop's own making.
    #[serde(rename = "gaps_own")]
    pub own: u64,
    /// Gaps the OS made (switches, faults).
    #[serde(rename = "gaps_os")]
    pub os: u64,
    /// Gaps nothing in the guest explains.
    #[serde(rename = "gaps_host")]
    pub host: u64,
}

/// What the kernel counted for one thread between two readings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct ThreadCounters {
    /// Involuntary context switches.
    pub involuntary_switches: i64,
    /// Voluntary context switches: the thread's sleeps (a `sleep` or `hybrid` wait that slept; a
    /// spinning worker makes next to none).
    pub voluntary_switches: i64,
    /// Page faults (minor + major).
    pub page_faults: i64,
    /// Time the thread was runnable but waiting for its CPU (schedstat), ns.
    pub runqueue_wait_ns: Option<u64>,
}

impl ThreadCounters {
    /// The counters from the thread's usage and scheduler statistics before and after (`None` where
    /// schedstat was not readable at either end).
    pub fn between(
        rusage: (Rusage, Rusage),
        schedstat: (Option<SchedStat>, Option<SchedStat>),
    ) -> ThreadCounters {
        let (r0, r1) = rusage;
        ThreadCounters {
            involuntary_switches: r1.nivcsw - r0.nivcsw,
            voluntary_switches: r1.nvcsw - r0.nvcsw,
            page_faults: (r1.minflt + r1.majflt) - (r0.minflt + r0.majflt),
            runqueue_wait_ns: match schedstat {
                (Some(a), Some(b)) => Some(b.wait_ns.saturating_sub(a.wait_ns)),
                _ => None,
            },
        }
    }
}

/// What the kernel counted on one core between two readings (each `None` when the core is unknown or
/// its counter was not readable).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct CoreCounters {
    /// Interrupts.
    pub interrupts: Option<u64>,
    /// Softirqs.
    pub softirqs: Option<u64>,
    /// Steal, ns (ticks of 1/USER_HZ s: coarse, and under-reported by some hosts).
    pub steal_ns: Option<u64>,
}

impl CoreCounters {
    /// The counters of `core` between the readings `before` and `after`; `hz` is USER_HZ ([`user_hz`]).
    pub fn between(
        before: &CpuCounters,
        after: &CpuCounters,
        core: Option<usize>,
        hz: u64,
    ) -> CoreCounters {
        CoreCounters {
            interrupts: delta_at(&before.interrupts, &after.interrupts, core),
            softirqs: delta_at(&before.softirqs, &after.softirqs, core),
            steal_ns: delta_at(&before.steal_ticks, &after.steal_ticks, core)
                .map(|t| t * 1_000_000_000 / hz),
        }
    }
}

/// The difference of a per-CPU counter at `core` between two readings.
pub fn delta_at(before: &[u64], after: &[u64], core: Option<usize>) -> Option<u64> {
    let c = core?;
    Some(after.get(c)?.saturating_sub(*before.get(c)?))
}

/// One reading of the calling thread's resource usage (`getrusage(RUSAGE_THREAD)`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Rusage {
    /// Involuntary context switches.
    pub nivcsw: i64,
    /// Voluntary context switches.
    pub nvcsw: i64,
    /// Minor page faults.
    pub minflt: i64,
    /// Major page faults.
    pub majflt: i64,
}

impl Rusage {
    /// Reads the calling thread's usage (one system call; zeros if it fails).
    pub fn thread() -> Rusage {
        // SAFETY: `ru` is a plain C struct, zero-initialised, that getrusage fills; it outlives the call.
        let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: RUSAGE_THREAD with a valid pointer to a rusage struct.
        let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut ru) };
        if rc != 0 {
            return Rusage::default();
        }
        Rusage {
            nivcsw: ru.ru_nivcsw,
            nvcsw: ru.ru_nvcsw,
            minflt: ru.ru_minflt,
            majflt: ru.ru_majflt,
        }
    }

    /// Whether `later` shows an involuntary switch or a page fault since `self`.
    pub(crate) fn disturbed_by(&self, later: &Rusage) -> bool {
        later.nivcsw > self.nivcsw || later.minflt > self.minflt || later.majflt > self.majflt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_a_per_cpu_table_and_skips_short_lines() {
        let t = "           CPU0       CPU1\n  0:         10          2   IO-APIC   2-edge      timer\nLOC:     100     200   Local timer interrupts\nERR:          0\n";
        assert_eq!(per_cpu_table(t), vec![110, 202]);
    }

    #[test]
    fn reads_steal_per_cpu() {
        let t = "cpu  1 2 3 4 5 6 7 9 0 0\ncpu0 1 1 1 1 1 1 1 3 0 0\ncpu1 1 1 1 1 1 1 1 6 0 0\nintr 5\n";
        assert_eq!(steal_ticks(t), vec![3, 6]);
    }

    #[test]
    fn parses_schedstat() {
        assert_eq!(
            SchedStat::parse("123 456 7\n"),
            Some(SchedStat {
                run_ns: 123,
                wait_ns: 456,
                slices: 7
            })
        );
        assert_eq!(SchedStat::parse("x"), None);
    }
}
