//! The machine a benchmark ran on: cores, CPU, kernel, clock source and virtualization, read from
//! `/proc`, `/sys`, `uname` and `systemd-detect-virt` (each field says `unknown` when it cannot be read).

use serde::Serialize;

use crate::runtime::host::facts::HostRt;

/// What the benchmark ran on.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Machine {
    /// Cores this process may run on (its affinity mask).
    pub cores: usize,
    /// Their ids.
    pub core_ids: Vec<usize>,
    /// CPU model name (`/proc/cpuinfo`).
    pub cpu: String,
    /// Kernel release (`uname -r`, i.e. `/proc/sys/kernel/osrelease`).
    pub kernel: String,
    /// Current clock source (`/sys/devices/system/clocksource/clocksource0/current_clocksource`).
    pub clocksource: String,
    /// Virtualization: `systemd-detect-virt` output, else the cpuinfo `hypervisor` flag, else the DMI
    /// product name.
    pub virtualization: String,
    /// 1-minute load average when the benchmark started (`/proc/loadavg`).
    pub loadavg_1min: f64,
    /// The starvation guard, isolated and nohz_full cores, governors (read, never changed).
    pub host_rt: HostRt,
    /// `Instant::now` against the TSC on the first two cores, and whether the TSC is sound there.
    pub clock: super::clock_cal::ClockCalibration,
}

fn read_trim(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
}

/// The 1-minute load average now (`/proc/loadavg`), `NaN` when it cannot be read.
pub fn loadavg_1min() -> f64 {
    read_trim("/proc/loadavg")
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

fn virtualization(cpuinfo: &str) -> String {
    let detected = std::process::Command::new("systemd-detect-virt")
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|s| !s.is_empty());
    let flag = cpuinfo
        .lines()
        .find(|l| l.starts_with("flags"))
        .is_some_and(|l| l.split_whitespace().any(|f| f == "hypervisor"));
    let dmi = read_trim("/sys/class/dmi/id/product_name");
    let mut parts = Vec::new();
    if let Some(d) = detected {
        parts.push(format!("systemd-detect-virt: {d}"));
    }
    if flag {
        parts.push("cpuinfo hypervisor flag".to_string());
    }
    if let Some(d) = dmi {
        parts.push(format!("dmi: {d}"));
    }
    if parts.is_empty() {
        "none detected".to_string()
    } else {
        parts.join("; ")
    }
}

impl Machine {
    /// Reads the machine's description.
    pub fn detect() -> Machine {
        let core_ids = crate::runtime::host::cores::allowed_cores();
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu = cpuinfo
            .lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split_once(':'))
            .map_or_else(|| "unknown".to_string(), |(_, v)| v.trim().to_string());
        Machine {
            cores: core_ids.len(),
            core_ids,
            cpu,
            kernel: read_trim("/proc/sys/kernel/osrelease").unwrap_or_else(|| "unknown".into()),
            clocksource: read_trim(
                "/sys/devices/system/clocksource/clocksource0/current_clocksource",
            )
            .unwrap_or_else(|| "unknown".into()),
            virtualization: virtualization(&cpuinfo),
            loadavg_1min: loadavg_1min(),
            host_rt: HostRt::read(),
            clock: super::clock_cal::calibrate(),
        }
    }

    /// One line for reports.
    pub fn line(&self) -> String {
        format!(
            "{} cores {:?} ({}), kernel {}, clocksource {}, virtualization: {}, load average {:.2}\n  {}\n  {}",
            self.cores,
            self.core_ids,
            self.cpu,
            self.kernel,
            self.clocksource,
            self.virtualization,
            self.loadavg_1min,
            self.host_rt.line(),
            self.clock.line()
        )
    }
}
