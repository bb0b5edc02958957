//! A projection of the loop onto the paper's hardware: three INMOS T800 transputer boards (section V).
//!
//! **Counted from the code.** [`FLOP_TABLE`] lists, per node and per period, the floating-point
//! operations (additions, subtractions, multiplications, divisions; comparisons, `abs`, `round`, `clamp`
//! and integer work are not counted) of each board's step on its worst-case path (a joint moving, the
//! command within its limits), read from `nodes/src`:
//!
//! * encoder board (`boards/encoder.rs`): per joint, counts to angle (`total as f64 * rad_per_count`: 1
//!   mul; the unwrapping is integer work) and one state-variable-filter step (`svf.rs`, `Svf::step`: three
//!   output rows `c0 w0 + c1 w1 + d q` and two state rows `a0 w0 + a1 w1 + b q`, each 3 mul + 2 add: 25);
//! * control board (`boards/control.rs`): once per period the sample instant in seconds (1 mul); per
//!   joint the reference (`trajectory.rs`, `QuinticCycle::sample`: 8 to place the instant in the cycle —
//!   offset, period `2 (T + dwell)`, `rem_euclid` counted as div + mul + sub, half period, shift — and
//!   `Quintic::sample`: 27 with 3 divisions), the P-P-PI law (`regulator.rs`, `PppiController::step`:
//!   velocity reference 4, acceleration reference 4, error 1, direct term 3, Tustin integrator with
//!   conditional integration 9: 21) and the tracking statistic (2);
//! * D/A board (`boards/dac.rs`): per joint `volts * codes_per_volt` (1 mul; rounding and clipping are
//!   not FLOPs).
//!
//! The plant is not projected: on the paper's test bed it was the real robot.
//!
//! **Link bytes.** The T800 would carry what the next board needs in single precision: encoder -> control
//! 9 floats (angle, filtered velocity and acceleration of 3 joints, 36 bytes), control -> D/A 3 floats
//! (12 bytes). deltaloop's own messages are larger (double precision, trace fields, a 24-byte frame header);
//! both are shown. Plant -> encoder and D/A -> plant were the boards' hardware interfaces (counters and
//! converters), not transputer links.
//!
//! **T800 figures** (INMOS T800-20 data): about 1.5 MFLOPS sustained in single precision at 20 MHz (one FLOP
//! ~0.67 us; [`T800_MFLOPS`]); links at 10 or 20 Mbit/s sending 11 bits per data byte (start bit, flag bit,
//! 8 data bits, stop bit; [`LINK_BITS_PER_BYTE`]). The link engines are DMA-driven and run beside the CPU.
//!
//! **Prediction.** Pipelined (each board works on the previous period's data, as the transputers did; the
//! links overlap with the compute): `Ts >= max(board compute, link transfer)`. Chained (everything in one
//! period, nothing overlapped): `Ts >= sum of board computes and link transfers`.

use serde::Serialize;

use deltaloop_nodes::messages::{Commands, CountsSample, DacCodes, JointStates, JOINTS};

/// Sustained single-precision floating-point rate of a T800 at 20 MHz, MFLOPS.
pub const T800_MFLOPS: f64 = 1.5;

/// Bits on the wire per data byte of a transputer link.
pub const LINK_BITS_PER_BYTE: f64 = 11.0;

/// Bytes of a deltaloop link frame's header (sequence number, sample instant, send instant: 3 x u64).
pub const FRAME_HEADER_BYTES: usize = 24;

/// One line of the FLOP count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct FlopItem {
    /// The board (`encoder`, `control`, `dac`).
    pub node: &'static str,
    /// What is computed.
    pub item: &'static str,
    /// Where in the code.
    pub source: &'static str,
    /// Additions and subtractions.
    pub adds: u32,
    /// Multiplications.
    pub muls: u32,
    /// Divisions.
    pub divs: u32,
    /// Whether it is done once per joint (else once per period).
    pub per_joint: bool,
}

impl FlopItem {
    /// FLOPs of one execution.
    pub const fn flops(&self) -> u32 {
        self.adds + self.muls + self.divs
    }

    /// FLOPs per period (times the 3 joints when per joint).
    pub const fn flops_per_period(&self) -> u32 {
        if self.per_joint {
            self.flops() * JOINTS as u32
        } else {
            self.flops()
        }
    }
}

/// The FLOP count of each board's step, per period (module docs).
pub const FLOP_TABLE: [FlopItem; 9] = [
    FlopItem {
        node: "encoder",
        item: "counts to angle",
        source: "boards/encoder.rs: total as f64 * rad_per_count",
        adds: 0,
        muls: 1,
        divs: 0,
        per_joint: true,
    },
    FlopItem {
        node: "encoder",
        item: "state-variable filter step",
        source: "svf.rs Svf::step: 5 rows of 3 mul + 2 add",
        adds: 10,
        muls: 15,
        divs: 0,
        per_joint: true,
    },
    FlopItem {
        node: "control",
        item: "sample instant in s",
        source: "boards/control.rs: sample_ns as f64 * 1e-9",
        adds: 0,
        muls: 1,
        divs: 0,
        per_joint: false,
    },
    FlopItem {
        node: "control",
        item: "place the instant in the move cycle",
        source: "trajectory.rs QuinticCycle::sample (rem_euclid = div + mul + sub)",
        adds: 5,
        muls: 2,
        divs: 1,
        per_joint: true,
    },
    FlopItem {
        node: "control",
        item: "quintic reference q, dq, ddq",
        source: "trajectory.rs Quintic::sample (Horner forms)",
        adds: 8,
        muls: 16,
        divs: 3,
        per_joint: true,
    },
    FlopItem {
        node: "control",
        item: "P-P-PI law with feedforward",
        source: "regulator.rs PppiController::step + Integrator::candidate",
        adds: 10,
        muls: 11,
        divs: 0,
        per_joint: true,
    },
    FlopItem {
        node: "control",
        item: "tracking statistic",
        source: "boards/control.rs: (r.q - y.q) * counts_per_rad",
        adds: 1,
        muls: 1,
        divs: 0,
        per_joint: true,
    },
    FlopItem {
        node: "dac",
        item: "volts to code",
        source: "boards/dac.rs: volts * codes_per_volt",
        adds: 0,
        muls: 1,
        divs: 0,
        per_joint: true,
    },
    FlopItem {
        node: "dac",
        item: "(rounding and clipping: no FLOPs)",
        source: "boards/dac.rs DacBoard::code",
        adds: 0,
        muls: 0,
        divs: 0,
        per_joint: true,
    },
];

/// FLOPs per period of one board (`encoder`, `control`, `dac`).
pub fn node_flops(node: &str) -> u32 {
    FLOP_TABLE
        .iter()
        .filter(|f| f.node == node)
        .map(FlopItem::flops_per_period)
        .sum()
}

/// One link's payload per period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LinkBytes {
    /// Link name.
    pub link: &'static str,
    /// What the T800 would send (single precision, only what the next board uses), bytes.
    pub t800_bytes: usize,
    /// deltaloop's message (`size_of`), bytes.
    pub deltaloop_payload_bytes: usize,
    /// deltaloop's frame (payload plus header), bytes.
    pub deltaloop_frame_bytes: usize,
    /// Whether it was a transputer link (else a hardware interface of a board).
    pub transputer_link: bool,
}

/// Bytes per period of each link.
pub fn link_bytes() -> [LinkBytes; 4] {
    let f = |link, t800_bytes, payload: usize, transputer_link| LinkBytes {
        link,
        t800_bytes,
        deltaloop_payload_bytes: payload,
        deltaloop_frame_bytes: payload + FRAME_HEADER_BYTES,
        transputer_link,
    };
    [
        f(
            "plant->encoder",
            0,
            std::mem::size_of::<CountsSample>(),
            false,
        ),
        f(
            "encoder->control",
            9 * 4,
            std::mem::size_of::<JointStates>(),
            true,
        ),
        f(
            "control->dac",
            JOINTS * 4,
            std::mem::size_of::<Commands>(),
            true,
        ),
        f("dac->plant", 0, std::mem::size_of::<DacCodes>(), false),
    ]
}

/// The projection at one link rate.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct T800Projection {
    /// Link rate, Mbit/s.
    pub link_mbit_s: f64,
    /// FLOP rate, MFLOPS.
    pub mflops: f64,
    /// Per board: (name, FLOPs per period, compute time s).
    pub boards: Vec<(String, u32, f64)>,
    /// Per transputer link: (name, bytes, transfer time s).
    pub links: Vec<(String, usize, f64)>,
    /// Predicted shortest Ts, pipelined (max of board and link times), s.
    pub pipelined_min_ts_s: f64,
    /// Predicted shortest Ts, chained (sum of all), s.
    pub chained_min_ts_s: f64,
    /// The paper's shortest Ts (section V), s.
    pub paper_min_ts_s: f64,
}

/// Projects the FLOP table and link bytes onto T800 boards at `mflops` and links at `link_mbit_s`.
pub fn project(mflops: f64, link_mbit_s: f64) -> T800Projection {
    let boards: Vec<(String, u32, f64)> = ["encoder", "control", "dac"]
        .iter()
        .map(|n| {
            let f = node_flops(n);
            (n.to_string(), f, f64::from(f) / (mflops * 1e6))
        })
        .collect();
    let links: Vec<(String, usize, f64)> = link_bytes()
        .iter()
        .filter(|l| l.transputer_link)
        .map(|l| {
            (
                l.link.to_string(),
                l.t800_bytes,
                l.t800_bytes as f64 * LINK_BITS_PER_BYTE / (link_mbit_s * 1e6),
            )
        })
        .collect();
    let all = boards.iter().map(|b| b.2).chain(links.iter().map(|l| l.2));
    let pipelined = all.clone().fold(0.0, f64::max);
    let chained = all.sum();
    T800Projection {
        link_mbit_s,
        mflops,
        boards,
        links,
        pipelined_min_ts_s: pipelined,
        chained_min_ts_s: chained,
        paper_min_ts_s: crate::paper::number("section_v.design.min_ts_s").unwrap_or(160e-6),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use deltaloop_nodes::svf::{Svf, SvfDiscretization};
    use deltaloop_nodes::trajectory::Quintic;
    use std::cell::Cell;
    use std::ops::{Add, Div, Mul, Sub};

    thread_local! {
        static OPS: Cell<(u32, u32, u32)> = const { Cell::new((0, 0, 0)) };
    }

    /// An f64 that counts the operations done on it.
    #[derive(Clone, Copy)]
    struct C(f64);
    fn bump(i: usize) {
        OPS.with(|o| {
            let mut v = o.get();
            match i {
                0 => v.0 += 1,
                1 => v.1 += 1,
                _ => v.2 += 1,
            }
            o.set(v)
        });
    }
    impl Add for C {
        type Output = C;
        fn add(self, o: C) -> C {
            bump(0);
            C(self.0 + o.0)
        }
    }
    impl Sub for C {
        type Output = C;
        fn sub(self, o: C) -> C {
            bump(0);
            C(self.0 - o.0)
        }
    }
    impl Mul for C {
        type Output = C;
        fn mul(self, o: C) -> C {
            bump(1);
            C(self.0 * o.0)
        }
    }
    impl Div for C {
        type Output = C;
        fn div(self, o: C) -> C {
            bump(2);
            C(self.0 / o.0)
        }
    }

    /// The quintic's count re-derived by evaluating its formulas with counting floats: the values equal the
    /// library's bit for bit (so the same operations were done), and the counts equal the table's line.
    #[test]
    fn quintic_count_rederived_with_counting_floats() {
        let (q0, q1, t0, t) = (0.3, 0.3 + 0.5 * std::f64::consts::PI, 0.01, 0.075);
        let lib = Quintic::new(q0, q1, t0, t).unwrap().sample(0.04);
        OPS.with(|o| o.set((0, 0, 0)));
        let (q0c, d, t0c, tc, ts) = (C(q0), C(q1 - q0), C(t0), C(t), C(0.04));
        let k = |v: f64| C(v);
        let tau = (ts - t0c) / tc;
        let t2 = tau * tau;
        let t3 = t2 * tau;
        let q = q0c + d * t3 * (k(10.0) + tau * (k(-15.0) + k(6.0) * tau));
        let dq = d / tc * k(30.0) * t2 * (k(1.0) + tau * (k(-2.0) + tau));
        let ddq = d / (tc * tc) * k(60.0) * tau * (k(1.0) + tau * (k(-3.0) + k(2.0) * tau));
        let (adds, muls, divs) = OPS.with(|o| o.get());
        assert_eq!(q.0.to_bits(), lib.q.to_bits());
        assert_eq!(dq.0.to_bits(), lib.dq.to_bits());
        assert_eq!(ddq.0.to_bits(), lib.ddq.to_bits());
        let row = FLOP_TABLE
            .iter()
            .find(|f| f.item == "quintic reference q, dq, ddq")
            .unwrap();
        assert_eq!((adds, muls, divs), (row.adds, row.muls, row.divs));
        assert_eq!(row.flops(), 27);
    }

    /// The SVF step's count re-derived from its coefficients: the order of the filter is read from its
    /// discrete transfer functions' common denominator (`a2 != 0`: 2 states), its direct feedthrough from
    /// the numerators (`b0 != 0` for velocity and acceleration: each output row needs the input term), and
    /// it has 3 outputs. A state-space step then takes 3 + 2 rows, each a dot product over 2 states and 1
    /// input: 3 multiplications and 2 additions per row.
    #[test]
    fn svf_count_rederived_from_its_coefficients() {
        let svf = Svf::new(
            200.0 * std::f64::consts::PI,
            0.5,
            50e-6,
            SvfDiscretization::Zoh,
        )
        .unwrap();
        let tf = svf.transfer();
        assert!(tf.q.a[2] != 0.0 && tf.v.a == tf.q.a && tf.a.a == tf.q.a);
        let states = 2u32;
        let feedthrough = u32::from(tf.v.b[0] != 0.0 || tf.a.b[0] != 0.0);
        assert_eq!(feedthrough, 1);
        let (outputs, row_len) = (3u32, states + feedthrough);
        let rows = outputs + states;
        let row = FLOP_TABLE
            .iter()
            .find(|f| f.item == "state-variable filter step")
            .unwrap();
        assert_eq!((row.adds, row.muls), (rows * (row_len - 1), rows * row_len));
        assert_eq!(row.flops(), 25);
    }

    #[test]
    fn boards_totals_and_projection() {
        assert_eq!(node_flops("encoder"), 3 * 26);
        assert_eq!(node_flops("control"), 1 + 3 * (8 + 27 + 21 + 2));
        assert_eq!(node_flops("dac"), 3);
        let p = project(1.5, 20.0);
        // control board: 175 FLOPs at 1.5 MFLOPS = 116.7 us, the largest item: the pipelined bound
        assert!((p.pipelined_min_ts_s - 175.0 / 1.5e6).abs() < 1e-12);
        // the encoder -> control link: 36 bytes x 11 bits at 20 Mbit/s = 19.8 us
        assert!((p.links[0].2 - 19.8e-6).abs() < 1e-12);
        let sum = (78.0 + 175.0 + 3.0) / 1.5e6 + (36.0 + 12.0) * 11.0 / 20e6;
        assert!((p.chained_min_ts_s - sum).abs() < 1e-12);
        // the paper's 0.16 ms lies between the two bounds
        assert!(p.pipelined_min_ts_s < p.paper_min_ts_s && p.paper_min_ts_s < p.chained_min_ts_s);
        let sizes = link_bytes();
        assert_eq!(sizes[1].deltaloop_payload_bytes, 72, "q, dq, ddq: nine f64");
        assert_eq!(sizes[2].deltaloop_payload_bytes, 24, "u: three f64");
        assert_eq!(sizes[0].deltaloop_payload_bytes, 12);
    }
}
