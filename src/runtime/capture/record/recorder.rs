//! The recorder: drains the stages' taps into the file, off the real-time threads.

use std::io::Write;
use std::sync::atomic::Ordering;

use super::codec::{put_varint, Codec};
use super::error::{Context as _, Result};
use super::format::{Header, Outcome, Trailer, FORMAT_VERSION, MAGIC, MAX_HEADER_BYTES, TRAILER};
use crate::runtime::stage::tap::{Drain, Ev, SOURCES};

/// The recorder: drains the taps into the file.
pub struct Recorder<W: Write> {
    gz: flate2::write::GzEncoder<W>,
    codecs: [Codec; SOURCES],
    buf: Vec<u8>,
    events: [u64; SOURCES],
    raw_bytes: u64,
    crc: crc32fast::Hasher,
    header_crc32: u32,
    error: Option<std::io::Error>,
}

impl<W: Write> Recorder<W> {
    /// Writes the header to `w` and starts the event stream.
    ///
    /// # Errors
    /// The write's I/O error.
    pub fn new(mut w: W, header: &Header) -> Result<Recorder<W>> {
        let json = serde_json::to_vec(header)?;
        let len = u32::try_from(json.len())
            .ok()
            .filter(|&l| l <= MAX_HEADER_BYTES)
            .with_context(|| {
                format!(
                    "record header of {} bytes: longer than {MAX_HEADER_BYTES}",
                    json.len()
                )
            })?;
        w.write_all(MAGIC)?;
        w.write_all(&FORMAT_VERSION.to_le_bytes())?;
        w.write_all(&len.to_le_bytes())?;
        w.write_all(&json)?;
        Ok(Recorder {
            gz: flate2::write::GzEncoder::new(w, flate2::Compression::default()),
            codecs: [Codec::new(header.ts_ns); SOURCES],
            buf: Vec::with_capacity(1 << 16),
            events: [0; SOURCES],
            raw_bytes: 0,
            crc: crc32fast::Hasher::new(),
            header_crc32: crc32fast::hash(&json),
            error: None,
        })
    }

    fn write_block(&mut self, src: u8, n: u64) {
        let mut head = Vec::with_capacity(24);
        head.push(src);
        put_varint(&mut head, n);
        put_varint(&mut head, self.buf.len() as u64);
        self.crc.update(&head);
        self.crc.update(&self.buf);
        self.raw_bytes += (head.len() + self.buf.len()) as u64;
        if self.error.is_none() {
            if let Err(e) = self
                .gz
                .write_all(&head)
                .and_then(|()| self.gz.write_all(&self.buf))
            {
                self.error = Some(e);
            }
        }
        self.buf.clear();
    }

    /// Drains what the rings hold now. Returns whether every tap is gone and its ring empty.
    pub fn drain_once(&mut self, drain: &mut Drain) -> bool {
        let mut all_done = true;
        for (i, rx) in drain.rx.iter_mut().enumerate() {
            let gone = rx.is_abandoned();
            let mut n = 0u64;
            while let Ok(ev) = rx.pop() {
                if matches!(ev, Ev::Hop { .. }) {
                    continue; // no decision: not recorded (a record's taps get none)
                }
                self.codecs[i].encode(&ev, &mut self.buf);
                n += 1;
                if self.buf.len() >= 1 << 15 {
                    self.events[i] += n;
                    self.write_block(i as u8, n);
                    n = 0;
                }
            }
            if n > 0 {
                self.events[i] += n;
                self.write_block(i as u8, n);
            }
            all_done &= gone;
        }
        all_done
    }

    /// Drains the rings every millisecond until every tap is gone (the run ended and its stages were
    /// dropped).
    pub fn drain_until_done(&mut self, drain: &mut Drain) {
        while !self.drain_once(drain) {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }

    /// Events lost so far to full rings.
    pub fn lost(drain: &Drain) -> u64 {
        drain.lost.load(Ordering::Relaxed)
    }

    /// Bytes of encoded events so far (before compression), and events per source.
    pub fn raw(&self) -> (u64, [u64; SOURCES]) {
        (self.raw_bytes, self.events)
    }

    /// Writes the trailer and ends the stream; returns the trailer and the writer.
    ///
    /// # Errors
    /// The first I/O error of the stream.
    pub fn finish(mut self, drain: &Drain, outcome: Outcome) -> Result<(Trailer, W)> {
        let trailer = Trailer {
            events: self.events,
            lost: Recorder::<W>::lost(drain),
            raw_bytes: self.raw_bytes,
            crc32: self.crc.clone().finalize(),
            header_crc32: self.header_crc32,
            outcome,
        };
        if let Some(e) = self.error.take() {
            return Err(e).context("writing the record");
        }
        let json = serde_json::to_vec(&trailer)?;
        let mut head = vec![TRAILER];
        put_varint(&mut head, json.len() as u64);
        self.gz.write_all(&head)?;
        self.gz.write_all(&json)?;
        let w = self.gz.finish().context("writing the record")?;
        Ok((trailer, w))
    }
}

#[cfg(test)]
mod tests {
    use crate::runtime::stage::tap::{taps, Ev};

    /// The plant's record is all its trajectory depends on: a real-time plant stage integrating ahead
    /// (two values in one interval, the second redoing the rest; a value kept pending for the next one; a
    /// gap of skipped periods; the drive watchdog's zero inside it), replayed from its events alone through
    /// the sim's schedule, stands where the stage stands, bit for bit.
    #[test]
    fn the_plants_record_replays_through_the_sims_schedule_bit_for_bit() {
        use crate::runtime::stage::plant::PlantStage;
        use crate::runtime::time::clock::Clock;
        use crate::runtime::time::timing::Timing;
        use crate::runtime::{Mode, Overrun, Policy};
        use deltaloop_channels::{link, LinkKind};
        use deltaloop_nodes::messages::{CountsSample, DacCodes};
        use deltaloop_sim::delta::{Configuration, DeltaParams, DeltaPlant, Interval, Latch};
        use deltaloop_sim::drive_watchdog::DriveWatchdog;

        const TS: u64 = 200_000;
        let plant =
            || DeltaPlant::new(&DeltaParams::lirmm(), Configuration::WholeRobot, 4).unwrap();
        let t = Timing {
            mode: Mode::Realtime,
            policy: Policy::Chained,
            ts_ns: TS,
            clock: Clock::start(),
            // far in the future: the latch instants are the test's, not the clock's
            t0_ns: 1_000_000_000,
            overrun: Overrun::Skip,
            wait: crate::runtime::time::wait::Wait::Spin,
        };
        let (mut dac_tx, rx) = link::<DacCodes>(LinkKind::Rtrb, 64, "dac->plant");
        let (tx, _enc_rx) = link::<CountsSample>(LinkKind::Rtrb, 64, "plant->encoder");
        let mut stage = PlantStage::new(plant(), rx, tx, 0)
            .with_drive_watchdog(DriveWatchdog::new(3 * TS / 2).unwrap());
        let (taps, mut drain) = taps(false);
        let [tap, ..] = taps;
        stage.rec = Some(tap);
        let mut send = |codes: [i32; 3], sample_ns: u64, at_ns: u64| {
            let c = DacCodes {
                codes,
                watchdog_zero: false,
            };
            dac_tx.send_payload(c, sample_ns, t.t0_ns + at_ns).unwrap();
        };
        stage.period(0, &t, t.clock.now_ns()).unwrap();
        send([-400, 300, 100], 0, 1_500);
        stage.poll(&t, t.clock.now_ns());
        send([-200, 100, 50], 0, 90_001);
        send([300, -300, 0], TS, TS + 2_000);
        stage.poll(&t, t.clock.now_ns());
        stage.period(1, &t, t.clock.now_ns()).unwrap();
        stage.period(2, &t, t.clock.now_ns()).unwrap();
        // periods 3 and 4 skipped: [t_3, t_5] integrated as one gap (the drive tripped at 2.51 Ts, before it)
        stage.period(5, &t, t.clock.now_ns()).unwrap();
        send([100, 200, -300], 5 * TS, 5 * TS + 150_000);
        stage.poll(&t, t.clock.now_ns());
        assert!(
            stage.drive_watchdog.unwrap().trips() >= 1,
            "the drive tripped"
        );
        // the replay, from the events alone
        let mut p = plant();
        let (mut open, mut latches) = (None, Vec::new());
        let (mut zeros, mut n) = (0, 0);
        while let Ok(ev) = drain.rx[0].pop() {
            n += 1;
            match ev {
                Ev::Begin { start_ns, periods } => {
                    open = Some(Interval {
                        start_ns,
                        periods,
                        period_ns: TS,
                    })
                }
                Ev::Latch {
                    at_ns,
                    codes,
                    sample_ns,
                } => {
                    zeros += u32::from(sample_ns.is_none());
                    latches.push(Latch { at_ns, codes });
                }
                Ev::End => {
                    p.advance_with_latches(open.take().unwrap(), &latches);
                    latches.clear();
                }
                Ev::Sample { .. } | Ev::Step { .. } | Ev::Hop { .. } => {}
            }
        }
        // the interval integrated ahead after the last sample, with the value that came in it
        assert_eq!(latches.len(), 1);
        p.advance_with_latches(open.take().unwrap(), &latches);
        assert!(zeros >= 1, "the drive's zero was recorded");
        assert!(n > 12);
        let bits = |p: &DeltaPlant| {
            let mut v = p.state_bits().to_vec();
            v.extend(p.command_volts().map(f64::to_bits));
            v
        };
        assert_eq!(bits(&p), bits(&stage.plant));
        assert_ne!(bits(&p), bits(&plant()), "it moved");
    }
}
