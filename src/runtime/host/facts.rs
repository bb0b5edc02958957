//! What the host does to a real-time thread, read (never changed) from `/proc` and `/sys`: the kernel's guard
//! for starved normal tasks (RT throttling, `sched_rt_runtime_us` of `sched_rt_period_us`; on kernels since
//! 6.12 the deadline fair server, `/sys/kernel/debug/sched/fair_server/cpuN/{runtime,period}` when debugfs
//! is mounted and readable), the isolated and `nohz_full` cores, and each core's frequency governor. Every
//! field says what could not be read rather than guess.

use serde::Serialize;

/// The starvation guard and the core setup.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct HostRt {
    /// `/proc/sys/kernel/sched_rt_runtime_us` (-1: no throttling; null: unreadable).
    pub sched_rt_runtime_us: Option<i64>,
    /// `/proc/sys/kernel/sched_rt_period_us`.
    pub sched_rt_period_us: Option<i64>,
    /// The fair server's runtime/period per CPU, ns (null: debugfs not mounted or not readable).
    pub fair_server: Option<Vec<(usize, u64, u64)>>,
    /// `/sys/devices/system/cpu/isolated` (empty: none; null: unreadable).
    pub isolated: Option<String>,
    /// `/sys/devices/system/cpu/nohz_full` (null: the kernel has no nohz_full support or it is unreadable).
    pub nohz_full: Option<String>,
    /// The frequency governor of each allowed core (null: no cpufreq, as in most VMs).
    pub governors: Vec<(usize, Option<String>)>,
}

fn read_trim(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
}

/// The kernel's RT throttling as a SCHED_FIFO thread meets it: the share of each period left to such
/// threads (1 when it is off, `None` when unreadable) and the period, us (1 s when unreadable). Two small
/// reads of `/proc/sys/kernel`, for a worker before its run.
pub fn rt_throttling() -> (Option<f64>, u64) {
    let num = |p: &str| read_trim(p).and_then(|s| s.parse::<i64>().ok());
    let h = HostRt {
        sched_rt_runtime_us: num("/proc/sys/kernel/sched_rt_runtime_us"),
        sched_rt_period_us: num("/proc/sys/kernel/sched_rt_period_us"),
        ..HostRt::default()
    };
    let period_us = h
        .sched_rt_period_us
        .and_then(|p| u64::try_from(p).ok())
        .filter(|&p| p > 0)
        .unwrap_or(1_000_000);
    (h.rt_share(), period_us)
}

impl HostRt {
    /// Reads them.
    pub fn read() -> HostRt {
        let cores = crate::runtime::host::cores::allowed_cores();
        let num = |p: &str| read_trim(p).and_then(|s| s.parse::<i64>().ok());
        let fair_server = {
            let v: Vec<(usize, u64, u64)> = cores
                .iter()
                .filter_map(|&c| {
                    let base = format!("/sys/kernel/debug/sched/fair_server/cpu{c}");
                    let r = read_trim(&format!("{base}/runtime"))?.parse().ok()?;
                    let p = read_trim(&format!("{base}/period"))?.parse().ok()?;
                    Some((c, r, p))
                })
                .collect();
            (!v.is_empty()).then_some(v)
        };
        HostRt {
            sched_rt_runtime_us: num("/proc/sys/kernel/sched_rt_runtime_us"),
            sched_rt_period_us: num("/proc/sys/kernel/sched_rt_period_us"),
            fair_server,
            isolated: read_trim("/sys/devices/system/cpu/isolated"),
            nohz_full: read_trim("/sys/devices/system/cpu/nohz_full"),
            governors: cores
                .iter()
                .map(|&c| {
                    (
                        c,
                        read_trim(&format!(
                            "/sys/devices/system/cpu/cpu{c}/cpufreq/scaling_governor"
                        )),
                    )
                })
                .collect(),
        }
    }

    /// The share of each period the starvation guard leaves to SCHED_FIFO threads, if it is known (RT
    /// throttling; the fair server takes `runtime/period` of each CPU for waiting normal tasks instead).
    pub fn rt_share(&self) -> Option<f64> {
        match (self.sched_rt_runtime_us, self.sched_rt_period_us) {
            (Some(r), Some(p)) if r >= 0 && p > 0 => Some(r as f64 / p as f64),
            (Some(-1), _) => Some(1.0),
            _ => None,
        }
    }

    /// One line for reports.
    pub fn line(&self) -> String {
        let guard = match (self.sched_rt_runtime_us, self.sched_rt_period_us) {
            (Some(-1), _) => "RT throttling off (sched_rt_runtime_us -1)".to_string(),
            (Some(r), Some(p)) => format!(
                "RT throttling {r} of {p} us ({:.0} ms per s left to normal tasks when FIFO threads spin)",
                (p - r) as f64 / p as f64 * 1000.0
            ),
            _ => "RT throttling unreadable".to_string(),
        };
        let fair = match &self.fair_server {
            Some(v) => v
                .iter()
                .map(|(c, r, p)| {
                    format!("cpu{c} {:.0}/{:.0} ms", *r as f64 * 1e-6, *p as f64 * 1e-6)
                })
                .collect::<Vec<_>>()
                .join(", "),
            None => "unreadable (debugfs)".to_string(),
        };
        let show = |v: &Option<String>| match v.as_deref() {
            None => "unreadable".to_string(),
            Some("") => "none".to_string(),
            Some(s) => s.to_string(),
        };
        let gov: Vec<String> = self
            .governors
            .iter()
            .map(|(c, g)| format!("cpu{c} {}", g.as_deref().unwrap_or("none (no cpufreq)")))
            .collect();
        format!(
            "starvation guard: {guard}; fair server: {fair}; isolated cores: {}; nohz_full: {}; governor: {}",
            show(&self.isolated),
            show(&self.nohz_full),
            gov.join(", ")
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rt_share_of_the_guard() {
        let mut h = HostRt {
            sched_rt_runtime_us: Some(950_000),
            sched_rt_period_us: Some(1_000_000),
            ..HostRt::default()
        };
        assert_eq!(h.rt_share(), Some(0.95));
        assert!(h.line().contains("50 ms per s"), "{}", h.line());
        h.sched_rt_runtime_us = Some(-1);
        assert_eq!(h.rt_share(), Some(1.0));
        h.sched_rt_runtime_us = None;
        assert_eq!(h.rt_share(), None);
    }
}
