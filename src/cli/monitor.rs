//! `run --monitor` (and `soak --monitor`, and `bench min-ts --monitor`: [`BenchMonitor`]): a live view of the running loop in the terminal, redrawn at
//! each progress report (every 200 ms) from the CLI's thread, never from the loop. It reads the lock-free
//! snapshot the stages store once a period ([`crate::runtime::account::live`]): per joint the tracking
//! error and the following error's peak against its limit, per node the p50, p99 and max step time of the
//! last second (to a quarter of an octave), the D/A values late or missing so far and the miss ratio,
//! the misses by cause (a live estimate, [`Causes`], from the gaps the workers classify as they run; the
//! report's attribution after the run is the exact one), and a sparkline of the error.
//!
//! The view draws on the alternate screen without raw mode, so Ctrl-C still interrupts the run as
//! without it (exit 130, outputs written); the screen is given back when the run ends. Where standard
//! output is not a terminal the command shows its progress line instead. The drawing is a pure function
//! of a [`Snapshot`] ([`draw`]), tested on ratatui's `TestBackend`.

use std::collections::VecDeque;
use std::io::Stdout;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use ratatui::backend::CrosstermBackend;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Paragraph, Sparkline};
use ratatui::{Frame, Terminal};

use crate::runtime::account::live::{self, bucket_high, BUCKETS};

/// Points of the error's sparkline kept (one a redraw: 40 s at 5 a second).
pub const HISTORY: usize = 200;

/// What the view shows at one redraw.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// The run: scenario, placement, mode, policy, Ts.
    pub title: String,
    /// Periods done.
    pub periods: u64,
    /// Periods asked for.
    pub requested: u64,
    /// Reference minus position of each joint at the last command, encoder counts.
    pub error_counts: [f64; 3],
    /// The largest following error so far of each joint, as a fraction of its limit (1 trips).
    pub peak_of_limit: [f64; 3],
    /// Step time of each node (plant, encoder, control, dac) over the last second: p50, p99, max, ns
    /// (none: no step in it).
    pub steps_ns: [Option<[u64; 3]>; 4],
    /// D/A values latched after their deadline so far.
    pub late: u64,
    /// Samples checked so far without a D/A value by their deadline (late or never).
    pub misses: u64,
    /// `misses` over the samples checked.
    pub miss_ratio: f64,
    /// The largest |error| of the three joints at each redraw, counts, oldest first.
    pub error_history: Vec<u64>,
    /// Gaps the workers classified so far: host, os, own (exact: what the report's attribution starts
    /// from).
    pub gaps: [u64; 3],
    /// The misses so far by cause, live estimate ([`Causes`]): host, os, own, unexplained.
    pub misses_by_cause: [u64; 4],
}

/// The live estimate of the misses' causes: the misses that came between two redraws are charged to the
/// gaps classified between them, in proportion to each cause's count (the remainder to the cause with the
/// most), or, when none came, to the cause of the latest gap seen (misses trail their gap by the D/A
/// board's depth), or else left unexplained. The report's attribution after the run (each miss charged to
/// the gap in its own window, `runtime::account::causes`) is the exact one.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Causes {
    misses: u64,
    gaps: [u64; 3],
    latest: Option<usize>,
    /// The estimate so far: host, os, own, unexplained.
    pub by_cause: [u64; 4],
}

impl Causes {
    /// Takes the counts at a redraw: `misses` so far and `gaps` (host, os, own) so far.
    pub fn update(&mut self, misses: u64, gaps: [u64; 3]) {
        let dm = misses.saturating_sub(self.misses);
        let dg: [u64; 3] = std::array::from_fn(|c| gaps[c].saturating_sub(self.gaps[c]));
        self.misses = self.misses.max(misses);
        self.gaps = gaps;
        let n: u64 = dg.iter().sum();
        let most = (0..3).max_by_key(|&c| (dg[c], c)).unwrap_or(2);
        if n > 0 {
            let mut given = 0;
            for (b, g) in self.by_cause.iter_mut().zip(dg) {
                let share = (dm as u128 * g as u128 / n as u128) as u64;
                *b += share;
                given += share;
            }
            self.by_cause[most] += dm - given;
            self.latest = Some(most);
        } else {
            self.by_cause[self.latest.unwrap_or(3)] += dm;
        }
    }
}

const NODES: [&str; 4] = ["plant", "encoder", "control", "dac"];

/// A bar of `width` cells filled to `fraction` (of 1), e.g. `[#####     ]`.
fn bar(fraction: f64, width: usize) -> String {
    let f = if fraction.is_finite() {
        fraction.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let n = (f * width as f64).round() as usize;
    format!("[{}{}]", "#".repeat(n), " ".repeat(width - n))
}

/// Draws `s` on `frame`: the pure rendering of the view.
pub fn draw(frame: &mut Frame, s: &Snapshot) {
    let [head, joints, boards, misses, spark] = Layout::vertical([
        Constraint::Length(3),
        Constraint::Length(6),
        Constraint::Length(7),
        Constraint::Length(5),
        Constraint::Min(3),
    ])
    .areas(frame.area());
    let pct = if s.requested > 0 {
        100.0 * s.periods as f64 / s.requested as f64
    } else {
        0.0
    };
    frame.render_widget(
        Paragraph::new(format!(
            "{}  period {} of {} ({pct:.1} %)  Ctrl-C ends the run",
            s.title, s.periods, s.requested
        ))
        .block(
            Block::default()
                .borders(Borders::ALL)
                .title(" deltaloop monitor "),
        ),
        head,
    );
    let mut lines = vec![Line::from(format!(
        "{:<8} {:>14}  {:<24}",
        "joint", "error (counts)", "following error / limit (peak)"
    ))];
    for j in 0..3 {
        lines.push(Line::from(format!(
            "{:<8} {:>14.1}  {} {:.3}",
            format!("joint {}", j + 1),
            s.error_counts[j],
            bar(s.peak_of_limit[j], 20),
            s.peak_of_limit[j]
        )));
    }
    frame.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(" tracking ")),
        joints,
    );
    step_times(frame, boards, &s.steps_ns);
    let [h, o, w, u] = s.misses_by_cause;
    let [gh, go, gw] = s.gaps;
    frame.render_widget(
        Paragraph::new(vec![
            Line::from(format!(
                "misses {} (miss ratio {:.2e}), of them late {}, never latched {}",
                s.misses,
                s.miss_ratio,
                s.late,
                s.misses.saturating_sub(s.late)
            )),
            Line::from(format!(
                "by cause (live estimate; exact in the report): host {h}, os {o}, own {w}, unexplained {u}"
            )),
            Line::from(format!("gaps so far: host {gh}, os {go}, own {gw}")),
        ])
        .block(Block::default().borders(Borders::ALL).title(" deadlines ")),
        misses,
    );
    frame.render_widget(
        Sparkline::default()
            .block(
                Block::default()
                    .borders(Borders::ALL)
                    .title(" max |error| of the joints, counts "),
            )
            .data(&s.error_history),
        spark,
    );
}

/// p50, p99 and max (the bucket's upper bound, ns) of bucket counts `c`, none when empty.
pub fn quantiles(c: &[u64; BUCKETS]) -> Option<[u64; 3]> {
    let n: u64 = c.iter().sum();
    if n == 0 {
        return None;
    }
    let at = |q: f64| {
        let want = ((q * n as f64).ceil() as u64).max(1);
        let mut cum = 0;
        for (i, &k) in c.iter().enumerate() {
            cum += k;
            if cum >= want {
                return bucket_high(i);
            }
        }
        bucket_high(BUCKETS - 1)
    };
    let max = c.iter().rposition(|&k| k > 0).map_or(0, bucket_high);
    Some([at(0.5), at(0.99), max])
}

/// The gaps classified so far in this process: host, os, own.
fn live_gaps() -> [u64; 3] {
    std::array::from_fn(|c| crate::runtime::account::causes::LIVE_GAPS[c].load(Relaxed))
}

type Counts = Box<[[u64; BUCKETS]; 4]>;

fn read_counts() -> Counts {
    let mut c: Counts = Box::new([[0; BUCKETS]; 4]);
    for (n, row) in live::live().steps.iter().enumerate() {
        for (i, b) in row.iter().enumerate() {
            c[n][i] = b.load(Relaxed);
        }
    }
    c
}

/// The step-time counts of the last second, to difference (the view's "last second").
#[derive(Default)]
struct StepWindow {
    counts: VecDeque<(Instant, Counts)>,
}

impl StepWindow {
    /// Each node's p50, p99 and max step time over the last second, now.
    fn update(&mut self, now: Instant) -> [Option<[u64; 3]>; 4] {
        let counts = read_counts();
        while self.counts.len() > 1 && now - self.counts[1].0 >= Duration::from_secs(1) {
            self.counts.pop_front();
        }
        let mut steps_ns = [None; 4];
        if let Some((_, old)) = self.counts.front() {
            for n in 0..4 {
                let mut d = [0u64; BUCKETS];
                for i in 0..BUCKETS {
                    d[i] = counts[n][i].wrapping_sub(old[n][i]);
                }
                steps_ns[n] = quantiles(&d);
            }
        }
        self.counts.push_back((now, counts));
        steps_ns
    }
}

/// The view of one run: its terminal, and what it keeps between redraws.
pub struct Monitor {
    terminal: Terminal<CrosstermBackend<Stdout>>,
    title: String,
    requested: u64,
    depth: u64,
    counts_per_rad: f64,
    steps: StepWindow,
    history: VecDeque<u64>,
    causes: Causes,
    gaps0: [u64; 3],
}

impl Monitor {
    /// Starts the view of a run (`title`, `requested` periods, the D/A board `depth` periods behind the
    /// sample, `counts_per_rad` encoder counts per motor radian): the snapshot enabled, the alternate
    /// screen entered.
    ///
    /// # Errors
    /// The terminal cannot be set up.
    pub fn start(
        title: String,
        requested: u64,
        depth: u64,
        counts_per_rad: f64,
    ) -> std::io::Result<Monitor> {
        let mut out = std::io::stdout();
        ratatui::crossterm::execute!(
            out,
            ratatui::crossterm::terminal::EnterAlternateScreen,
            ratatui::crossterm::cursor::Hide
        )?;
        let terminal = Terminal::new(CrosstermBackend::new(out))?;
        live::enable();
        let gaps0 = live_gaps();
        Ok(Monitor {
            causes: Causes::default(),
            gaps0,
            terminal,
            title,
            requested,
            depth,
            counts_per_rad,
            steps: StepWindow::default(),
            history: VecDeque::with_capacity(HISTORY),
        })
    }

    /// The snapshot after `periods` periods, now.
    fn snapshot(&mut self, periods: u64) -> Snapshot {
        let steps_ns = self.steps.update(Instant::now());
        let f = |a: &std::sync::atomic::AtomicU64| f64::from_bits(a.load(Relaxed));
        let error_counts: [f64; 3] = std::array::from_fn(|j| {
            (f(&live::live().q_ref[j]) - f(&live::live().q_meas[j])) * self.counts_per_rad
        });
        let worst = error_counts
            .iter()
            .map(|e| e.abs())
            .fold(0.0, f64::max)
            .min(u64::MAX as f64) as u64;
        if self.history.len() == HISTORY {
            self.history.pop_front();
        }
        self.history.push_back(worst);
        let checked = periods.saturating_sub(1 + self.depth);
        let misses = checked.saturating_sub(live::live().on_time.load(Relaxed));
        let now_gaps = live_gaps();
        let gaps: [u64; 3] = std::array::from_fn(|c| now_gaps[c].saturating_sub(self.gaps0[c]));
        self.causes.update(misses, gaps);
        Snapshot {
            title: self.title.clone(),
            periods,
            requested: self.requested,
            error_counts,
            peak_of_limit: std::array::from_fn(|j| f(&live::live().peak_of_limit[j])),
            steps_ns,
            late: live::live().late.load(Relaxed),
            misses,
            miss_ratio: if checked > 0 {
                misses as f64 / checked as f64
            } else {
                0.0
            },
            error_history: self.history.iter().copied().collect(),
            gaps,
            misses_by_cause: self.causes.by_cause,
        }
    }

    /// Redraws the view after `periods` periods (a failed draw is skipped: the run goes on).
    pub fn tick(&mut self, periods: u64) {
        let s = self.snapshot(periods);
        let _ = self.terminal.draw(|f| draw(f, &s));
    }
}

impl Drop for Monitor {
    fn drop(&mut self) {
        live::disable();
        let _ = ratatui::crossterm::execute!(
            self.terminal.backend_mut(),
            ratatui::crossterm::terminal::LeaveAlternateScreen,
            ratatui::crossterm::cursor::Show
        );
    }
}

/// What the benchmark's view (`bench min-ts --monitor`) shows at one redraw.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchSnapshot {
    /// The benchmark: `bench min-ts`, its configurations and rounds.
    pub title: String,
    /// The configuration running (`split chained rtrb`).
    pub configuration: String,
    /// Its place in the list, from 0.
    pub index: usize,
    /// Configurations in the list.
    pub configurations: usize,
    /// The round running (none: the searches).
    pub round: Option<usize>,
    /// Rounds after the searches.
    pub rounds: usize,
    /// Runs of this configuration's searches so far (probes).
    pub probes: u64,
    /// Runs of the rounds so far, of `rounds * configurations`.
    pub round_runs: u64,
    /// The run's sampling period, ns.
    pub ts_ns: u64,
    /// The run's periods.
    pub cycles: u64,
    /// Periods done of the run (its control board's).
    pub periods: u64,
    /// The run's samples so far without a D/A value by their deadline (late or never).
    pub misses: u64,
    /// `misses` over the samples checked.
    pub miss_ratio: f64,
    /// The run's misses by cause, live estimate ([`Causes`]): host, os, own, unexplained.
    pub misses_by_cause: [u64; 4],
    /// Gaps the run's workers classified so far: host, os, own.
    pub gaps: [u64; 3],
    /// Step time of each node over the last second: p50, p99, max, ns (none: no step in it).
    pub steps_ns: [Option<[u64; 3]>; 4],
    /// The benchmark's latest progress line (the last probe's verdict, the phase).
    pub last: String,
    /// Wall time since the benchmark started, s.
    pub elapsed_s: f64,
}

/// Draws `s` on `frame`: the pure rendering of the benchmark's view.
pub fn draw_bench(frame: &mut Frame, s: &BenchSnapshot) {
    let [head, run, boards, progress, last] = Layout::vertical([
        Constraint::Length(3),
        Constraint::Length(5),
        Constraint::Length(7),
        Constraint::Length(4),
        Constraint::Min(3),
    ])
    .areas(frame.area());
    frame.render_widget(
        Paragraph::new(format!(
            "{}  {:.0} s  Ctrl-C ends the benchmark",
            s.title, s.elapsed_s
        ))
        .block(
            Block::default()
                .borders(Borders::ALL)
                .title(" deltaloop bench monitor "),
        ),
        head,
    );
    let phase = match s.round {
        None => format!("search, probe {}", s.probes),
        Some(r) => format!("round {} of {}", r + 1, s.rounds),
    };
    let pct = if s.cycles > 0 {
        100.0 * s.periods.min(s.cycles) as f64 / s.cycles as f64
    } else {
        0.0
    };
    let [h, o, w, u] = s.misses_by_cause;
    let [gh, go, gw] = s.gaps;
    frame.render_widget(
        Paragraph::new(vec![
            Line::from(format!(
                "configuration {} of {}: {}  ({phase})  Ts {:.3} us, period {} of {} ({pct:.0} %)",
                s.index + 1,
                s.configurations,
                s.configuration,
                s.ts_ns as f64 * 1e-3,
                s.periods.min(s.cycles),
                s.cycles
            )),
            Line::from(format!(
                "misses {} (miss ratio {:.2e}); by cause (live estimate): host {h}, os {o}, own {w}, unexplained {u}",
                s.misses, s.miss_ratio
            )),
            Line::from(format!("gaps so far: host {gh}, os {go}, own {gw}")),
        ])
        .block(Block::default().borders(Borders::ALL).title(" this run ")),
        run,
    );
    step_times(frame, boards, &s.steps_ns);
    let searched = match s.round {
        None => s.index,
        Some(_) => s.configurations,
    };
    let total_rounds = (s.rounds * s.configurations) as u64;
    let round_done = s.round_runs.saturating_sub(u64::from(s.round.is_some()));
    frame.render_widget(
        Paragraph::new(vec![
            Line::from(format!(
                "searches {} {searched} of {} configurations done",
                bar(searched as f64 / s.configurations.max(1) as f64, 20),
                s.configurations
            )),
            Line::from(format!(
                "rounds   {} {round_done} of {total_rounds} runs done",
                bar(round_done as f64 / total_rounds.max(1) as f64, 20)
            )),
        ])
        .block(Block::default().borders(Borders::ALL).title(" progress ")),
        progress,
    );
    frame.render_widget(
        Paragraph::new(s.last.clone())
            .block(Block::default().borders(Borders::ALL).title(" latest ")),
        last,
    );
}

/// The benchmark's view: a thread of its own (not the benchmark's, never the loop's) redraws it five
/// times a second from [`live::BENCH`] and the loop's snapshot; the benchmark's progress lines come
/// through [`BenchMonitor::line`]. Ctrl-C gives the terminal back and ends the process (exit 130), as
/// the benchmark ends without the view (it writes its outputs only at its end).
pub struct BenchMonitor {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    line: std::sync::Arc<std::sync::Mutex<String>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// What the benchmark's view knows of the benchmark before it starts.
#[derive(Debug, Clone)]
pub struct BenchPlan {
    /// The title (the command, its configurations and rounds).
    pub title: String,
    /// The configurations, in the benchmark's order.
    pub labels: Vec<String>,
    /// Each one's D/A board depth, periods (0 chained, 3 pipelined).
    pub depths: Vec<u64>,
    /// Rounds after the searches.
    pub rounds: usize,
}

impl BenchMonitor {
    /// Starts the view of the benchmark `plan`: the alternate screen entered, the loop's snapshot
    /// enabled, the redrawing thread started.
    ///
    /// # Errors
    /// The terminal cannot be set up.
    pub fn start(plan: BenchPlan) -> std::io::Result<BenchMonitor> {
        use std::sync::atomic::AtomicBool;
        let mut out = std::io::stdout();
        ratatui::crossterm::execute!(
            out,
            ratatui::crossterm::terminal::EnterAlternateScreen,
            ratatui::crossterm::cursor::Hide
        )?;
        let mut terminal = Terminal::new(CrosstermBackend::new(out))?;
        let interrupt = crate::cli::output::interrupt_flag();
        live::enable();
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let line = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let (stop2, line2) = (stop.clone(), line.clone());
        let thread = std::thread::Builder::new()
            .name("deltaloop-monitor".into())
            .spawn(move || {
                let began = Instant::now();
                let mut view = BenchView::default();
                while !stop2.load(Relaxed) {
                    if interrupt.load(Relaxed) {
                        leave(&mut terminal);
                        eprintln!("bench min-ts: interrupted (Ctrl-C)");
                        std::process::exit(130);
                    }
                    let last = line2.lock().map(|l| l.clone()).unwrap_or_default();
                    let s = view.snapshot(&plan, last, began.elapsed().as_secs_f64());
                    let _ = terminal.draw(|f| draw_bench(f, &s));
                    std::thread::sleep(Duration::from_millis(200));
                }
                leave(&mut terminal);
            })?;
        Ok(BenchMonitor {
            stop,
            line,
            thread: Some(thread),
        })
    }

    /// The benchmark's latest progress line.
    pub fn line(&self, l: &str) {
        if let Ok(mut g) = self.line.lock() {
            l.clone_into(&mut g);
        }
    }
}

/// Gives the terminal back: the snapshot disabled, the main screen and the cursor restored.
fn leave(terminal: &mut Terminal<CrosstermBackend<Stdout>>) {
    live::disable();
    let _ = ratatui::crossterm::execute!(
        terminal.backend_mut(),
        ratatui::crossterm::terminal::LeaveAlternateScreen,
        ratatui::crossterm::cursor::Show
    );
}

impl Drop for BenchMonitor {
    fn drop(&mut self) {
        self.stop.store(true, Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What the benchmark's view keeps between redraws: the run it watches and that run's figures.
#[derive(Default)]
struct BenchView {
    run: u64,
    steps: StepWindow,
    causes: Causes,
    gaps0: [u64; 3],
}

impl BenchView {
    fn snapshot(&mut self, plan: &BenchPlan, last: String, elapsed_s: f64) -> BenchSnapshot {
        let b = &live::BENCH;
        let run = b.runs.load(Relaxed);
        if run != self.run {
            // a new run: its own step times, misses and gaps
            self.run = run;
            self.steps = StepWindow::default();
            self.causes = Causes::default();
            self.gaps0 = live_gaps();
        }
        let index = b.target.load(Relaxed) as usize;
        let round = b.round.load(Relaxed);
        let depth = plan.depths.get(index).copied().unwrap_or(0);
        let periods = if live::live().on_time.load(Relaxed) + live::live().late.load(Relaxed) > 0
            || live::live().control_period.load(Relaxed) > 0
        {
            live::live().control_period.load(Relaxed) + 1
        } else {
            0
        };
        let checked = periods.saturating_sub(1 + depth);
        let misses = checked.saturating_sub(live::live().on_time.load(Relaxed));
        let now_gaps = live_gaps();
        let gaps: [u64; 3] = std::array::from_fn(|c| now_gaps[c].saturating_sub(self.gaps0[c]));
        self.causes.update(misses, gaps);
        BenchSnapshot {
            title: plan.title.clone(),
            configuration: plan.labels.get(index).cloned().unwrap_or_default(),
            index,
            configurations: plan.labels.len(),
            round: (round > 0).then(|| round as usize - 1),
            rounds: plan.rounds,
            probes: b.probes.load(Relaxed),
            round_runs: b.round_runs.load(Relaxed),
            ts_ns: b.ts_ns.load(Relaxed),
            cycles: b.cycles.load(Relaxed),
            periods,
            misses,
            miss_ratio: if checked > 0 {
                misses as f64 / checked as f64
            } else {
                0.0
            },
            misses_by_cause: self.causes.by_cause,
            gaps,
            steps_ns: self.steps.update(Instant::now()),
            last,
            elapsed_s,
        }
    }
}

/// Each node's step time over the last second (p50, p99, max, ns; `-` where none was measured), in `area`.
fn step_times(frame: &mut Frame, area: Rect, steps: &[Option<[u64; 3]>]) {
    let mut lines = vec![Line::from(format!(
        "{:<8} {:>10} {:>10} {:>10}",
        "node", "p50 ns", "p99 ns", "max ns"
    ))];
    for (n, p) in NODES.iter().zip(steps) {
        lines.push(Line::from(match p {
            Some([p50, p99, max]) => format!("{n:<8} {p50:>10} {p99:>10} {max:>10}"),
            None => format!("{n:<8} {:>10} {:>10} {:>10}", "-", "-", "-"),
        }));
    }
    frame.render_widget(
        Paragraph::new(lines).block(
            Block::default()
                .borders(Borders::ALL)
                .title(" step time, last second "),
        ),
        area,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::backend::TestBackend;

    fn screen(s: &Snapshot, w: u16, h: u16) -> String {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| draw(f, s)).unwrap();
        let b = t.backend().buffer().clone();
        (0..h)
            .map(|y| (0..w).map(|x| b[(x, y)].symbol()).collect::<String>())
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn snapshot() -> Snapshot {
        Snapshot {
            title: "main-job: io-control realtime chained, Ts = 50.0 us".into(),
            periods: 10_000,
            requested: 40_000,
            error_counts: [12.5, -3.0, 0.25],
            peak_of_limit: [0.5, 0.05, 1.0],
            steps_ns: [
                Some([900, 2_047, 5_119]),
                Some([300, 400, 1_000]),
                None,
                Some([1, 2, 3]),
            ],
            late: 4,
            misses: 7,
            miss_ratio: 7e-4,
            error_history: vec![1, 5, 12, 3],
            gaps: [3, 1, 2],
            misses_by_cause: [4, 1, 2, 0],
        }
    }

    /// The view shows every figure of its snapshot where it belongs.
    #[test]
    fn the_view_shows_its_snapshot() {
        let text = screen(&snapshot(), 100, 30);
        for want in [
            "deltaloop monitor",
            "period 10000 of 40000 (25.0 %)",
            "joint 1            12.5  [##########          ] 0.500",
            "joint 2            -3.0  [#                   ] 0.050",
            "joint 3             0.2  [####################] 1.000",
            "plant           900       2047       5119",
            "control           -          -          -",
            "misses 7 (miss ratio 7.00e-4), of them late 4, never latched 3",
            "by cause (live estimate; exact in the report): host 4, os 1, own 2, unexplained 0",
            "gaps so far: host 3, os 1, own 2",
            "max |error| of the joints, counts",
        ] {
            assert!(text.contains(want), "{want}\n{text}");
        }
    }

    /// A smaller terminal still draws (cut, not a panic), and the same snapshot draws the same screen.
    #[test]
    fn the_view_is_a_function_of_its_snapshot() {
        let s = snapshot();
        assert_eq!(screen(&s, 100, 30), screen(&s, 100, 30));
        let small = screen(&s, 20, 5);
        assert!(small.contains("deltaloop"), "{small}");
        let mut other = s.clone();
        other.late = 5;
        assert_ne!(screen(&s, 100, 30), screen(&other, 100, 30));
    }

    /// A redraw's misses go to that redraw's gaps in proportion, or to the latest gap's cause, or are
    /// unexplained before any gap; the estimate always adds up to the misses.
    #[test]
    fn misses_are_charged_to_the_gaps_around_them() {
        let mut c = Causes::default();
        c.update(2, [0, 0, 0]);
        assert_eq!(c.by_cause, [0, 0, 0, 2], "no gap yet");
        c.update(12, [2, 0, 1]);
        assert_eq!(
            c.by_cause,
            [7, 0, 3, 2],
            "10 misses over 2 host and 1 own gaps"
        );
        c.update(15, [2, 0, 1]);
        assert_eq!(
            c.by_cause,
            [10, 0, 3, 2],
            "no new gap: the latest's cause (host, the most)"
        );
        c.update(16, [2, 5, 1]);
        assert_eq!(c.by_cause, [10, 1, 3, 2]);
        assert_eq!(c.by_cause.iter().sum::<u64>(), 16);
        c.update(16, [9, 9, 9]);
        assert_eq!(
            c.by_cause.iter().sum::<u64>(),
            16,
            "gaps without misses charge nothing"
        );
    }

    fn bench_snapshot() -> BenchSnapshot {
        BenchSnapshot {
            title: "bench min-ts: 4 configurations, 3 rounds".into(),
            configuration: "split chained rtrb".into(),
            index: 1,
            configurations: 4,
            round: None,
            rounds: 3,
            probes: 7,
            round_runs: 0,
            ts_ns: 12_500,
            cycles: 20_000,
            periods: 5_000,
            misses: 9,
            miss_ratio: 1.8e-3,
            misses_by_cause: [2, 3, 4, 0],
            gaps: [1, 2, 3],
            steps_ns: [
                Some([900, 2_047, 5_119]),
                None,
                Some([300, 400, 1_000]),
                None,
            ],
            last: "[2/4] split chained rtrb: Ts 12.000 us x 20000 cycles -> miss 2.00e-2 fail"
                .into(),
            elapsed_s: 42.0,
        }
    }

    fn bench_screen(s: &BenchSnapshot, w: u16, h: u16) -> String {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| draw_bench(f, s)).unwrap();
        let b = t.backend().buffer().clone();
        (0..h)
            .map(|y| (0..w).map(|x| b[(x, y)].symbol()).collect::<String>())
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// The benchmark's view shows which configuration runs, in which phase, at which Ts, the run's
    /// misses by cause, the progress through the searches and the rounds, and the latest line.
    #[test]
    fn the_bench_view_shows_its_snapshot() {
        let s = bench_snapshot();
        let text = bench_screen(&s, 120, 24);
        for want in [
            "deltaloop bench monitor",
            "bench min-ts: 4 configurations, 3 rounds  42 s",
            "configuration 2 of 4: split chained rtrb  (search, probe 7)  Ts 12.500 us, period 5000 of 20000 (25 %)",
            "misses 9 (miss ratio 1.80e-3); by cause (live estimate): host 2, os 3, own 4, unexplained 0",
            "gaps so far: host 1, os 2, own 3",
            "plant           900       2047       5119",
            "encoder           -          -          -",
            "searches [#####               ] 1 of 4 configurations done",
            "rounds   [                    ] 0 of 12 runs done",
            "-> miss 2.00e-2 fail",
        ] {
            assert!(text.contains(want), "{want}\n{text}");
        }
        let mut r = s.clone();
        r.round = Some(1);
        r.round_runs = 6;
        let text = bench_screen(&r, 120, 24);
        for want in [
            "(round 2 of 3)",
            "searches [####################] 4 of 4 configurations done",
            "rounds   [########            ] 5 of 12 runs done",
        ] {
            assert!(text.contains(want), "{want}\n{text}");
        }
        assert_eq!(bench_screen(&r, 120, 24), bench_screen(&r, 120, 24));
        assert!(
            bench_screen(&r, 20, 5).contains("deltaloop"),
            "a small terminal draws"
        );
    }

    #[test]
    fn quantiles_of_bucket_counts() {
        let mut c = [0u64; BUCKETS];
        assert_eq!(quantiles(&c), None);
        c[live::bucket(1_000)] = 98;
        c[live::bucket(50_000)] = 2;
        let [p50, p99, max] = quantiles(&c).unwrap();
        assert_eq!(p50, bucket_high(live::bucket(1_000)));
        assert_eq!(p99, bucket_high(live::bucket(50_000)));
        assert_eq!(max, p99);
        assert!((1_000..1_300).contains(&p50), "{p50}");
    }
}
