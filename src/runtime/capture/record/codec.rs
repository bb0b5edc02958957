//! The event stream's coding: LEB128 varints, zigzag for signed differences, and each source's delta
//! coding of its events against what it predicts from the ones before.

use crate::runtime::stage::tap::{Ev, Sent};

pub(super) fn put_varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push((v as u8) | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

pub(super) fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

pub(super) fn unzigzag(v: u64) -> i64 {
    ((v >> 1) as i64) ^ -((v & 1) as i64)
}

/// Reads a LEB128 varint from `bytes` at `*pos`; `None` when it runs off the end or past 64 bits.
pub(super) fn get_varint(bytes: &[u8], pos: &mut usize) -> Option<u64> {
    let mut v: u64 = 0;
    for shift in (0..64).step_by(7) {
        let b = *bytes.get(*pos)?;
        *pos += 1;
        v |= u64::from(b & 0x7F).checked_shl(shift)?;
        if b & 0x80 == 0 {
            if shift == 63 && b > 1 {
                return None;
            }
            return Some(v);
        }
    }
    None
}

/// The state of one source's delta coding: what each field is predicted from.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Codec {
    ts_ns: u64,
    k: u64,
    sample_ns: u64,
    iv_start: u64,
    iv_end: u64,
    codes: [i32; 3],
    latch_sample: u64,
    plant_k: u64,
}

const STEP: u8 = 0;
const BEGIN: u8 = 1;
const LATCH: u8 = 2;
const END: u8 = 3;
const SAMPLE: u8 = 4;
/// Tag bit: every field of the event is as predicted (its varints are left out): a board's step of the next
/// period on its own sample, a one-period interval following the last, the next period's sample.
const PLAIN: u8 = 0x80;

impl Codec {
    pub(super) fn new(ts_ns: u64) -> Codec {
        Codec {
            ts_ns,
            ..Codec::default()
        }
    }

    fn d(a: u64, b: u64) -> u64 {
        zigzag(a.wrapping_sub(b) as i64)
    }

    fn u(base: u64, z: u64) -> u64 {
        base.wrapping_add(unzigzag(z) as u64)
    }

    pub(super) fn encode(&mut self, ev: &Ev, buf: &mut Vec<u8>) {
        match *ev {
            // the step's times are not recorded (a replay measures none)
            Ev::Step {
                k,
                ke,
                sample_ns,
                input_ns,
                out,
                ..
            } => {
                let o = match out {
                    Sent::Held => 0,
                    Sent::Sent => 1,
                    Sent::Full => 2,
                    Sent::Gone => 3,
                };
                let tag = STEP | o << 3 | u8::from(input_ns.is_some()) << 5;
                let predicted = self
                    .sample_ns
                    .wrapping_add(k.wrapping_sub(self.k).wrapping_mul(self.ts_ns));
                let v = [
                    Self::d(k, self.k.wrapping_add(1)),
                    Self::d(ke, k),
                    Self::d(sample_ns, predicted),
                    input_ns.map_or(0, |i| Self::d(i, sample_ns)),
                ];
                if v == [0; 4] {
                    buf.push(tag | PLAIN);
                } else {
                    buf.push(tag);
                    let n = if input_ns.is_some() { 4 } else { 3 };
                    for x in &v[..n] {
                        put_varint(buf, *x);
                    }
                }
                self.k = k;
                self.sample_ns = sample_ns;
            }
            Ev::Begin { start_ns, periods } => {
                let d = Self::d(start_ns, self.iv_end);
                if d == 0 && periods == 1 {
                    buf.push(BEGIN | PLAIN);
                } else {
                    buf.push(BEGIN);
                    put_varint(buf, d);
                    put_varint(buf, periods);
                }
                self.iv_start = start_ns;
                self.iv_end = start_ns.wrapping_add(periods.wrapping_mul(self.ts_ns));
            }
            Ev::Latch {
                at_ns,
                codes,
                sample_ns,
            } => {
                buf.push(LATCH | u8::from(sample_ns.is_some()) << 3);
                put_varint(buf, Self::d(at_ns, self.iv_start));
                for (c, p) in codes.iter().zip(&mut self.codes) {
                    put_varint(buf, zigzag(i64::from(*c) - i64::from(*p)));
                    *p = *c;
                }
                if let Some(s) = sample_ns {
                    put_varint(buf, Self::d(s, self.latch_sample.wrapping_add(self.ts_ns)));
                    self.latch_sample = s;
                }
            }
            Ev::End => buf.push(END),
            Ev::Sample { k, sent, .. } => {
                let d = Self::d(k, self.plant_k.wrapping_add(1));
                if d == 0 {
                    buf.push(SAMPLE | u8::from(sent) << 3 | PLAIN);
                } else {
                    buf.push(SAMPLE | u8::from(sent) << 3);
                    put_varint(buf, d);
                }
                self.plant_k = k;
            }
            // a frame's hop is no decision: a record's taps get none (`tap::taps`), and the recorder
            // leaves out any that came (it counts only what it encodes)
            Ev::Hop { .. } => {}
        }
    }

    pub(super) fn decode(&mut self, bytes: &[u8], pos: &mut usize) -> Option<Ev> {
        let full = *bytes.get(*pos)?;
        *pos += 1;
        let plain = full & PLAIN != 0;
        let tag = full & !PLAIN;
        let mut v = || {
            if plain {
                Some(0)
            } else {
                get_varint(bytes, pos)
            }
        };
        Some(match tag & 7 {
            STEP => {
                let out = match (tag >> 3) & 3 {
                    0 => Sent::Held,
                    1 => Sent::Sent,
                    2 => Sent::Full,
                    _ => Sent::Gone,
                };
                let k = Self::u(self.k.wrapping_add(1), v()?);
                let ke = Self::u(k, v()?);
                let predicted = self
                    .sample_ns
                    .wrapping_add(k.wrapping_sub(self.k).wrapping_mul(self.ts_ns));
                let sample_ns = Self::u(predicted, v()?);
                let input_ns = if tag >> 5 & 1 == 1 {
                    Some(Self::u(sample_ns, v()?))
                } else {
                    None
                };
                if tag >> 6 != 0 {
                    return None;
                }
                self.k = k;
                self.sample_ns = sample_ns;
                Ev::Step {
                    k,
                    ke,
                    sample_ns,
                    input_ns,
                    out,
                    step_ns: 0,
                    hop_ns: None,
                }
            }
            BEGIN if tag == BEGIN => {
                let start_ns = Self::u(self.iv_end, v()?);
                let periods = if plain { 1 } else { v()? };
                self.iv_start = start_ns;
                self.iv_end = start_ns.wrapping_add(periods.wrapping_mul(self.ts_ns));
                Ev::Begin { start_ns, periods }
            }
            LATCH if tag >> 4 == 0 && !plain => {
                let at_ns = Self::u(self.iv_start, v()?);
                let mut codes = [0; 3];
                for (c, p) in codes.iter_mut().zip(&mut self.codes) {
                    let n = i64::from(*p) + unzigzag(v()?);
                    *c = i32::try_from(n).ok()?;
                    *p = *c;
                }
                let sample_ns = if tag >> 3 & 1 == 1 {
                    let s = Self::u(self.latch_sample.wrapping_add(self.ts_ns), v()?);
                    self.latch_sample = s;
                    Some(s)
                } else {
                    None
                };
                Ev::Latch {
                    at_ns,
                    codes,
                    sample_ns,
                }
            }
            END if tag == END && !plain => Ev::End,
            SAMPLE if tag >> 4 == 0 => {
                let k = Self::u(self.plant_k.wrapping_add(1), v()?);
                self.plant_k = k;
                Ev::Sample {
                    k,
                    sent: tag >> 3 & 1 == 1,
                    step_ns: 0,
                }
            }
            _ => return None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_round_trip_through_the_delta_coding() {
        let evs = [
            Ev::Begin {
                start_ns: 0,
                periods: 1,
            },
            Ev::Latch {
                at_ns: 12_345,
                codes: [-2048, 2047, 0],
                sample_ns: Some(0),
            },
            Ev::Latch {
                at_ns: 40_000,
                codes: [0; 3],
                sample_ns: None,
            },
            Ev::End,
            Ev::Sample {
                k: 1,
                sent: true,
                step_ns: 0,
            },
            Ev::Step {
                k: 7,
                ke: 9,
                sample_ns: 3 * 50_000,
                input_ns: Some(2 * 50_000),
                out: Sent::Full,
                step_ns: 0,
                hop_ns: None,
            },
            // as predicted: one byte
            Ev::Step {
                k: 8,
                ke: 8,
                sample_ns: 4 * 50_000,
                input_ns: Some(4 * 50_000),
                out: Sent::Sent,
                step_ns: 0,
                hop_ns: None,
            },
            Ev::Begin {
                start_ns: 50_000,
                periods: 1,
            },
            Ev::Begin {
                start_ns: 100_000,
                periods: 3,
            },
            Ev::Sample {
                k: 2,
                sent: false,
                step_ns: 0,
            },
            Ev::Step {
                k: u64::MAX,
                ke: 0,
                sample_ns: u64::MAX,
                input_ns: None,
                out: Sent::Gone,
                step_ns: 0,
                hop_ns: None,
            },
        ];
        let mut enc = Codec::new(50_000);
        let mut buf = Vec::new();
        for e in &evs {
            enc.encode(e, &mut buf);
        }
        let mut dec = Codec::new(50_000);
        let mut pos = 0;
        for e in &evs {
            assert_eq!(dec.decode(&buf, &mut pos).as_ref(), Some(e));
        }
        assert_eq!(pos, buf.len());
        assert_eq!(dec.decode(&buf, &mut pos), None, "nothing after the end");
        // a step, an interval and a sample as predicted take a byte each
        let mut c = Codec::new(50_000);
        let mut b = Vec::new();
        for e in [
            Ev::Begin {
                start_ns: 0,
                periods: 1,
            },
            Ev::Sample {
                k: 1,
                sent: true,
                step_ns: 0,
            },
            Ev::Step {
                k: 1,
                ke: 1,
                sample_ns: 50_000,
                input_ns: Some(50_000),
                out: Sent::Sent,
                step_ns: 0,
                hop_ns: None,
            },
        ] {
            c.encode(&e, &mut b);
        }
        assert_eq!(b.len(), 3);
    }

    /// A record keeps no time: a step's compute time and its input's hop, and the plant's compute time,
    /// are left out (the bytes are those of the same events without them), and a frame's hop is no event.
    #[test]
    fn the_times_are_not_recorded() {
        let step = |step_ns, hop_ns| Ev::Step {
            k: 3,
            ke: 3,
            sample_ns: 150_000,
            input_ns: Some(100_000),
            out: Sent::Sent,
            step_ns,
            hop_ns,
        };
        let sample = |step_ns| Ev::Sample {
            k: 1,
            sent: true,
            step_ns,
        };
        let bytes = |evs: &[Ev]| {
            let mut c = Codec::new(50_000);
            let mut b = Vec::new();
            for e in evs {
                c.encode(e, &mut b);
            }
            b
        };
        let hop = Ev::Hop {
            seq: 7,
            sample_ns: 100_000,
            hop_ns: 321,
        };
        assert_eq!(
            bytes(&[sample(4_321), hop, step(1_234, Some(567))]),
            bytes(&[sample(0), step(0, None)])
        );
    }

    #[test]
    fn zigzag_and_varints_cover_the_extremes() {
        for v in [0i64, 1, -1, i64::MAX, i64::MIN] {
            assert_eq!(unzigzag(zigzag(v)), v);
            let mut b = Vec::new();
            put_varint(&mut b, zigzag(v));
            let mut pos = 0;
            assert_eq!(get_varint(&b, &mut pos), Some(zigzag(v)));
        }
        // 11 continuation bytes: past 64 bits, refused
        let mut pos = 0;
        assert_eq!(get_varint(&[0xFF; 11], &mut pos), None);
    }
}
