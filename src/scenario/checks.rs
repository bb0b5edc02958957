//! Every bound a scenario is held to, checked before anything is built.

use deltaloop_number::{Bound, OutOfRange};
use serde::Deserialize;

use crate::runtime::faults::inject::Injection;

use super::data::*;
use super::error::ScenarioError;

type Result<T> = std::result::Result<T, ScenarioError>;

impl FaultsSection {
    /// Checks the injections against the run: at most
    /// [`MAX_INJECTIONS`](crate::runtime::faults::inject::MAX_INJECTIONS), each within the run's `cycles`
    /// and the counter's `width_bits` ([`Injection::check_all`]); `name` as [`Scenario::check_sizes`]
    /// takes it.
    ///
    /// # Errors
    /// The first bad one, with its text and the bound.
    pub fn check_injections(
        &self,
        cycles: u64,
        width_bits: u32,
        name: &dyn Fn(&'static str) -> String,
    ) -> Result<()> {
        Injection::check_all(&self.inject, cycles, width_bits).map_err(|error| {
            ScenarioError::Injection {
                name: name("faults.inject"),
                error,
            }
        })
    }
}

impl LoopSection {
    /// The two watchdogs' bounds: `watchdog_periods` >= 1 when given, else `watchdog_ms` within
    /// (0, 60000] ms; `drive_watchdog_ms` within [0, 60000] ms (0: none). `name` turns a key into what the
    /// user wrote (`"--watchdog-ms "` or `"loop.watchdog_ms = "`).
    ///
    /// # Errors
    /// The first value out of its range, named, with the bound.
    pub fn check_watchdogs(&self, name: &dyn Fn(&'static str) -> String) -> Result<()> {
        match self.watchdog_periods {
            Some(p) => OutOfRange::test(
                name("loop.watchdog_periods"),
                p,
                "",
                Bound::AtLeast(1u32.into()),
                "",
            )?,
            None => OutOfRange::test(
                name("loop.watchdog_ms"),
                self.watchdog_ms,
                " ms",
                Bound::AboveUpTo(0.0.into(), 60_000.0.into()),
                " ms",
            )?,
        }
        OutOfRange::test(
            name("loop.drive_watchdog_ms"),
            self.drive_watchdog_ms,
            " ms",
            Bound::Within(0.0.into(), 60_000.0.into()),
            " ms (0: none)",
        )?;
        Ok(())
    }

    /// The hybrid wait's margin, when given, within [0, 1e6] us, whatever the wait (a margin given to a
    /// spinning wait is unused, but a NaN is still bad input); the peer timeout, when given, within
    /// (0, 3600] s. `name` as [`LoopSection::check_watchdogs`].
    ///
    /// # Errors
    /// The margin or the timeout out of its range, named, with the bound.
    pub fn check_wait_margin(&self, name: &dyn Fn(&'static str) -> String) -> Result<()> {
        if let Some(s) = self.peer_timeout_s {
            OutOfRange::test(
                name("loop.peer_timeout_s"),
                s,
                " s",
                Bound::AboveUpTo(0.0.into(), 3600.0.into()),
                " s",
            )?;
        }
        if let Some(us) = self.wait_margin_us {
            OutOfRange::test(
                name("loop.wait_margin_us"),
                us,
                " us",
                Bound::Within(0.0.into(), 1e6.into()),
                " us",
            )?;
        }
        Ok(())
    }
}

impl Scenario {
    /// Checks the run's length and sizes (sampling time, periods, trace rows, link capacity, substeps,
    /// loads, trajectory times) before anything is built. `name` turns a scenario key (`loop.ts_s`) into
    /// what the user wrote before the value: `"loop.ts_s = "` for a file's key, `"--ts "` for the flag
    /// that set it.
    ///
    /// # Errors
    /// The first value out of its bounds, with the value and the bound.
    pub fn check_sizes(&self, trace: bool, name: &dyn Fn(&'static str) -> String) -> Result<()> {
        let t = &self.timing;
        let tr = &self.trajectory;
        let f = &self.faults;
        OutOfRange::test(
            name("loop.ts_s"),
            t.ts_s,
            " s",
            Bound::Within(1e-7.into(), 1.0.into()),
            " s",
        )?;
        if t.cycles == 0 {
            OutOfRange::test(
                name("loop.duration_s"),
                t.duration_s,
                " s",
                Bound::Above(0.0.into()),
                format!(
                    " (or give {})",
                    name("loop.cycles").trim_end_matches([' ', '='])
                ),
            )?;
        }
        let periods = if t.cycles > 0 {
            t.cycles as f64
        } else {
            (t.duration_s / t.ts_s).round()
        };
        if periods > MAX_CYCLES as f64 {
            return Err(ScenarioError::TooLong {
                periods,
                cycles_name: name("loop.cycles"),
                cycles: t.cycles,
                duration_name: name("loop.duration_s"),
                duration_s: t.duration_s,
                ts_name: name("loop.ts_s"),
                ts_s: t.ts_s,
            });
        }
        if trace && periods > MAX_TRACE_ROWS as f64 {
            return Err(ScenarioError::TraceTooLong { periods });
        }
        OutOfRange::test(
            name("loop.link_capacity"),
            t.link_capacity,
            " frames",
            Bound::Within(4u32.into(), MAX_LINK_CAPACITY.into()),
            "",
        )?;
        t.check_watchdogs(name)?;
        t.check_wait_margin(name)?;
        OutOfRange::test(
            name("robot.substeps"),
            self.robot.substeps,
            "",
            Bound::Within(1u32.into(), MAX_SUBSTEPS.into()),
            "",
        )?;
        let l = &self.load_ns;
        for (name, ns) in [
            ("plant", l.plant),
            ("encoder", l.encoder),
            ("control", l.control),
            ("dac", l.dac),
        ] {
            OutOfRange::test(
                format!("load_ns.{name} = "),
                ns,
                " ns",
                Bound::AtMost(MAX_LOAD_NS.into()),
                " ns (10 ms: a node's load)",
            )?;
        }
        for (key, v, lo, hi) in [
            ("trajectory.start_s", tr.start_s, 0.0, 3600.0),
            ("trajectory.move_s", tr.move_s, 1e-4, 3600.0),
            ("trajectory.dwell_s", tr.dwell_s, 0.0, 3600.0),
            ("trajectory.distance_counts", tr.distance_counts, -1e7, 1e7),
            ("faults.ferror_s", f.ferror_s, 0.0, 10.0),
            ("faults.min_ferror_counts", f.min_ferror_counts, 1.0, 1e9),
            ("faults.velocity_hold_s", f.velocity_hold_s, 0.0, 10.0),
            ("faults.stuck_s", f.stuck_s, 1e-4, 10.0),
            (
                "faults.max_ferror_counts",
                f.max_ferror_counts,
                f.min_ferror_counts.max(1.0),
                1e9,
            ),
            (
                "faults.max_motor_speed_rad_s",
                f.max_motor_speed_rad_s.unwrap_or(1.0),
                1e-3,
                1e6,
            ),
        ] {
            OutOfRange::test(name(key), v, "", Bound::Within(lo.into(), hi.into()), "")?;
        }
        f.check_injections(self.cycles(), 32, name)?;
        Ok(())
    }
}

/// A scenario file gives a run's length as `loop.cycles` or as `loop.duration_s`, not both (as `--cycles`
/// and `--duration` conflict): with both, `cycles` would win and `duration_s` be silently dropped. (Only a
/// file the user wrote is checked: the scenario a record carries is serialized with every key.)
///
/// # Errors
/// Both keys in `text`'s `[loop]`, named.
pub fn check_one_length(text: &str) -> Result<()> {
    /// The keys given, whatever their values (those are the scenario's to judge).
    #[derive(Deserialize)]
    struct Given {
        #[serde(rename = "loop", default)]
        timing: Option<LoopGiven>,
    }
    #[derive(Deserialize)]
    struct LoopGiven {
        cycles: Option<serde::de::IgnoredAny>,
        duration_s: Option<serde::de::IgnoredAny>,
    }
    let given: Given = toml::from_str(text)?;
    if let Some(LoopGiven {
        cycles: Some(_),
        duration_s: Some(_),
    }) = given.timing
    {
        return Err(ScenarioError::BothLengths);
    }
    Ok(())
}
