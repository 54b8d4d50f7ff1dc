//! The recorder's history between its two threads. The tap thread (the
//! recorder's stage, scheduled below every stage) copies each pending sample
//! of every tap into a record taken from that topic's free list and queues
//! it; the writer thread ([`crate::tape`]) encodes, derives, draws and
//! writes the queued records, then hands them back.
//!
//! Copying is all the tap thread does, so it keeps up with the taps even
//! when the writer does not: a tap buffers 128 samples (a tenth of a second
//! at 1 kHz), the spool [`Depth::records`] per topic (4 s of the run by
//! default, less when the links make a cycle large). The records are made
//! once, with room for their topic's payload at the run's link count, so
//! copying allocates nothing. When every record of a topic is queued and
//! its tap holds more, the tap thread leaves them in the tap's own buffer
//! and counts the pass (`history_full`); if the tap then overflows, the
//! loss shows as gaps in the state and trace cycles, which the writer
//! counts (the other topics carry no cycle of their own to count by).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TryRecvError};
use std::sync::Arc;

use bus::messages::{
    phase, CommandHeader, ReferenceHeader, SetpointMsg, StateHeader, TraceHeader, TrackingMsg,
};
use bus::open::Taps;
use bus::ports::{SliceTap, StructTap};
use bus::topics::{self, Topic};
use serde::Serialize;

/// How many records each topic's spool holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Depth {
    pub records: usize,
    /// The topics' payload room, in values, at this run's link count.
    links: usize,
}

impl Depth {
    /// `history_s` seconds at `rate_hz`, but no more than `budget_bytes` of
    /// records over all topics, and never fewer than a tap's own buffer.
    pub fn of(rate_hz: f64, links: usize, history_s: f64, budget_bytes: u64) -> Self {
        let wanted = (history_s.max(0.0) * rate_hz.max(0.0)).ceil() as usize;
        let per_cycle = Self::cycle_bytes(links).max(1);
        let affordable = usize::try_from(budget_bytes / per_cycle as u64).unwrap_or(usize::MAX);
        let records = wanted.min(affordable).max(bus::topics::BUFFER);
        Depth { records, links }
    }

    /// One cycle's records over all topics, in bytes.
    pub fn cycle_bytes(links: usize) -> usize {
        // A record's slot in its free list and in its queue, and its payload.
        fn one<H>(topic: &Topic, links: usize) -> usize {
            2 * std::mem::size_of::<Entry<H>>() + topic.values_per_link * links * 8
        }
        one::<StateHeader>(&topics::STATE, links)
            + one::<SetpointMsg>(&topics::SETPOINT, links)
            + one::<TrackingMsg>(&topics::TRACKING, links)
            + one::<ReferenceHeader>(&topics::REFERENCE, links)
            + one::<CommandHeader>(&topics::COMMAND, links)
            + one::<TraceHeader>(&topics::TRACE, links)
    }

    /// The spool's bytes at this depth.
    pub fn bytes(&self) -> u64 {
        (self.records * Self::cycle_bytes(self.links)) as u64
    }
}

/// One sample, copied.
#[derive(Debug)]
pub struct Entry<H> {
    header: H,
    payload: Vec<f64>,
}

/// The writer thread is gone (it stopped on a failure): nothing more can be
/// queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriterGone;

/// One topic's tap-thread end.
struct TopicIn<H> {
    free: Receiver<Entry<H>>,
    queued: SyncSender<Entry<H>>,
    /// A record taken from the free list that found no sample.
    spare: Option<Entry<H>>,
    in_flight: Arc<AtomicUsize>,
}

/// One topic's writer-thread end.
pub struct TopicOut<H> {
    queued: Receiver<Entry<H>>,
    free: SyncSender<Entry<H>>,
    in_flight: Arc<AtomicUsize>,
}

fn topic<H: Copy + Default>(records: usize, payload: usize) -> (TopicIn<H>, TopicOut<H>) {
    let (free_tx, free_rx) = sync_channel(records);
    let (queued_tx, queued_rx) = sync_channel(records);
    for _ in 0..records {
        // Never full: the channel holds `records`.
        let _ = free_tx.try_send(Entry {
            header: H::default(),
            payload: Vec::with_capacity(payload),
        });
    }
    let in_flight = Arc::new(AtomicUsize::new(0));
    (
        TopicIn {
            free: free_rx,
            queued: queued_tx,
            spare: None,
            in_flight: Arc::clone(&in_flight),
        },
        TopicOut {
            queued: queued_rx,
            free: free_tx,
            in_flight,
        },
    )
}

/// What one pass of the tap thread did on one topic.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct Copied {
    count: usize,
    /// Every record was queued while the tap held more: they wait in its
    /// buffer (`count` is then not all it held).
    full: bool,
}

impl<H> TopicIn<H> {
    /// Copies samples with `take` (one a call, false when none is pending)
    /// while a record is free; `pending` says whether the tap holds more.
    fn copy(
        &mut self,
        mut take: impl FnMut(&mut Entry<H>) -> bool,
        pending: impl Fn() -> bool,
    ) -> Result<Copied, WriterGone> {
        let mut copied = Copied::default();
        loop {
            let entry = match self.spare.take() {
                Some(e) => Some(e),
                None => match self.free.try_recv() {
                    Ok(e) => Some(e),
                    Err(TryRecvError::Empty) => None,
                    Err(TryRecvError::Disconnected) => return Err(WriterGone),
                },
            };
            let Some(mut entry) = entry else {
                copied.full = pending();
                return Ok(copied);
            };
            if !take(&mut entry) {
                self.spare = Some(entry);
                return Ok(copied);
            }
            self.in_flight.fetch_add(1, Ordering::Release);
            // Never full: there are only as many records as it holds.
            self.queued.try_send(entry).map_err(|_| WriterGone)?;
            copied.count += 1;
        }
    }

    fn queued(&self) -> usize {
        self.in_flight.load(Ordering::Acquire)
    }
}

/// A sample into a record: the header copied, the payload into its room.
fn fill<H: Copy>(entry: &mut Entry<H>, header: &H, payload: &[f64]) {
    entry.header = *header;
    entry.payload.clear();
    entry.payload.extend_from_slice(payload);
}

impl<H: Copy + std::fmt::Debug + bus::iceoryx2::prelude::ZeroCopySend> TopicIn<H> {
    fn copy_slices(&mut self, tap: &SliceTap<H>) -> Result<Copied, WriterGone> {
        self.copy(|e| tap.take_one(|h, p| fill(e, h, p)), || tap.has_samples())
    }

    fn copy_structs(&mut self, tap: &StructTap<H>) -> Result<Copied, WriterGone> {
        self.copy(|e| tap.take_one(|m| e.header = *m), || tap.has_samples())
    }
}

/// Whether the tap thread's end is still there after a drain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Open {
    Yes,
    /// Dropped: what was queued before has been handed out.
    Closed,
}

impl<H> TopicOut<H> {
    /// Hands each record's sample queued when it is called to `each`
    /// (header and payload, as [`SliceTap::drain`] hands them), oldest
    /// first, and gives the records back. Not those queued meanwhile: a
    /// writer slower than the stack still comes to every topic.
    pub fn drain(&self, mut each: impl FnMut(&H, &[f64])) -> Open {
        // At least what is queued: a record is counted before it is sent.
        let queued = self.in_flight.load(Ordering::Acquire);
        let mut handed = 0;
        loop {
            match self.queued.try_recv() {
                Ok(entry) => {
                    each(&entry.header, &entry.payload);
                    self.in_flight.fetch_sub(1, Ordering::Release);
                    // Never full; gone only with the tap thread's end.
                    let _ = self.free.try_send(entry);
                    handed += 1;
                    if handed >= queued {
                        return Open::Yes;
                    }
                }
                Err(TryRecvError::Empty) => return Open::Yes,
                Err(TryRecvError::Disconnected) => return Open::Closed,
            }
        }
    }

    /// A struct topic's messages, as [`StructTap::drain`] hands them.
    pub fn drain_structs(&self, mut each: impl FnMut(&H)) -> Open {
        self.drain(|h, _| each(h))
    }
}

/// The spool's numbers for the recorder's report.
#[derive(Debug, Default, Clone, Copy, Serialize)]
pub struct HistoryCounts {
    /// Records per topic.
    pub history_depth: usize,
    /// The spool's size, MiB (at most `--history-mib`).
    pub history_size_mib: f64,
    /// The most records of one topic queued at once.
    pub history_peak: usize,
    /// Passes that found every record of a topic queued while its tap held
    /// more (they waited in the tap's buffer).
    pub history_full: u64,
    /// The most samples one tap held when a pass emptied it (of its 128: at
    /// 128 it may have lost some). Passes that found the spool full are not
    /// in it: `history_full` counts them.
    pub tap_peak: usize,
}

/// What a pass of the tap thread found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pass {
    /// A DONE state was among the samples.
    pub done: bool,
    /// A tap still holds samples: its spool was full.
    pub left: bool,
}

/// The tap thread's end of every topic.
pub struct SpoolIn {
    setpoint: TopicIn<SetpointMsg>,
    reference: TopicIn<ReferenceHeader>,
    tracking: TopicIn<TrackingMsg>,
    command: TopicIn<CommandHeader>,
    trace: TopicIn<TraceHeader>,
    // Last, so that it is dropped last: the writer ends on it.
    state: TopicIn<StateHeader>,
    counts: HistoryCounts,
}

/// The writer thread's end of every topic.
pub struct SpoolOut {
    pub setpoint: TopicOut<SetpointMsg>,
    pub reference: TopicOut<ReferenceHeader>,
    pub tracking: TopicOut<TrackingMsg>,
    pub command: TopicOut<CommandHeader>,
    pub trace: TopicOut<TraceHeader>,
    pub state: TopicOut<StateHeader>,
}

/// Both ends of a spool of `depth`.
pub fn spool(depth: Depth) -> (SpoolIn, SpoolOut) {
    let (n, r) = (depth.links, depth.records);
    let room = |t: &Topic| t.values_per_link * n;
    let (setpoint_in, setpoint) = topic(r, room(&topics::SETPOINT));
    let (reference_in, reference) = topic(r, room(&topics::REFERENCE));
    let (tracking_in, tracking) = topic(r, room(&topics::TRACKING));
    let (command_in, command) = topic(r, room(&topics::COMMAND));
    let (trace_in, trace) = topic(r, room(&topics::TRACE));
    let (state_in, state) = topic(r, room(&topics::STATE));
    let counts = HistoryCounts {
        history_depth: r,
        history_size_mib: depth.bytes() as f64 / f64::from(1u32 << 20),
        ..HistoryCounts::default()
    };
    (
        SpoolIn {
            setpoint: setpoint_in,
            reference: reference_in,
            tracking: tracking_in,
            command: command_in,
            trace: trace_in,
            state: state_in,
            counts,
        },
        SpoolOut {
            setpoint,
            reference,
            tracking,
            command,
            trace,
            state,
        },
    )
}

impl SpoolIn {
    /// Copies everything pending in `taps` that there is room for.
    ///
    /// # Errors
    /// [`WriterGone`] once the writer thread has stopped.
    pub fn copy(&mut self, taps: &Taps) -> Result<Pass, WriterGone> {
        let passes = [
            self.setpoint.copy_structs(&taps.setpoint)?,
            self.reference.copy_slices(&taps.reference)?,
            self.tracking.copy_structs(&taps.tracking)?,
            self.command.copy_slices(&taps.command)?,
            self.trace.copy_slices(&taps.trace)?,
        ];
        let mut done = false;
        let states = self.state.copy(
            |e| {
                taps.state.take_one(|h, p| {
                    done |= h.phase == phase::DONE;
                    fill(e, h, p);
                })
            },
            || taps.state.has_samples(),
        )?;
        let mut left = false;
        for pass in passes.iter().chain([&states]) {
            left |= pass.full;
            self.counts.history_full += u64::from(pass.full);
            if !pass.full {
                self.counts.tap_peak = self.counts.tap_peak.max(pass.count);
            }
        }
        let peak = [
            self.setpoint.queued(),
            self.reference.queued(),
            self.tracking.queued(),
            self.command.queued(),
            self.trace.queued(),
            self.state.queued(),
        ]
        .into_iter()
        .max()
        .unwrap_or(0);
        self.counts.history_peak = self.counts.history_peak.max(peak);
        Ok(Pass { done, left })
    }

    /// What the spool saw so far.
    pub fn counts(&self) -> HistoryCounts {
        self.counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[global_allocator]
    static ALLOC: bus::alloc_count::Counting = bus::alloc_count::Counting;

    /// A source of `n` samples numbered from `next`, three values each.
    struct Source {
        next: u64,
        end: u64,
    }

    impl Source {
        fn take(&mut self, e: &mut Entry<u64>) -> bool {
            if self.next == self.end {
                return false;
            }
            let v = self.next as f64;
            fill(e, &self.next, &[v, v + 0.5, v + 0.25]);
            self.next += 1;
            true
        }
    }

    fn drained(out: &TopicOut<u64>) -> (Vec<u64>, Open) {
        let mut seen = Vec::new();
        let open = out.drain(|h, p| {
            assert_eq!(p, [*h as f64, *h as f64 + 0.5, *h as f64 + 0.25]);
            seen.push(*h);
        });
        (seen, open)
    }

    #[test]
    fn the_depth_is_seconds_of_the_run_within_the_budget() {
        let mib = 1u64 << 20;
        let n6 = Depth::of(1000.0, 6, 4.0, 64 * mib);
        assert_eq!(n6.records, 4000);
        assert!(n6.bytes() < 16 * mib, "{}", n6.bytes());
        let n1024 = Depth::of(1000.0, 1024, 4.0, 64 * mib);
        assert!(n1024.records < 1000, "{}", n1024.records);
        assert!(n1024.bytes() <= 64 * mib, "{}", n1024.bytes());
        // Never shallower than a tap's own buffer.
        assert_eq!(Depth::of(1000.0, 6, 0.0, 64 * mib).records, 128);
        assert_eq!(Depth::of(1000.0, 1024, 4.0, 0).records, 128);
    }

    #[test]
    fn a_full_spool_leaves_the_rest_in_the_tap_and_takes_it_later() {
        let (mut tap_end, writer_end) = topic::<u64>(4, 3);
        let mut source = Source { next: 0, end: 10 };
        let copied = tap_end.copy(|e| source.take(e), || true).unwrap();
        assert_eq!((copied.count, copied.full), (4, true));
        assert_eq!(source.next, 4, "a sample was taken without room for it");
        assert_eq!(tap_end.queued(), 4);
        assert_eq!(drained(&writer_end), (vec![0, 1, 2, 3], Open::Yes));
        assert_eq!(tap_end.queued(), 0);
        let copied = tap_end.copy(|e| source.take(e), || true).unwrap();
        assert_eq!((copied.count, copied.full), (4, true));
        assert_eq!(drained(&writer_end).0, vec![4, 5, 6, 7]);
        let copied = tap_end.copy(|e| source.take(e), || true).unwrap();
        assert_eq!((copied.count, copied.full), (2, false));
        assert_eq!(drained(&writer_end).0, vec![8, 9]);
    }

    #[test]
    fn the_writer_sees_everything_queued_before_the_tap_end_is_dropped() {
        let (mut tap_end, writer_end) = topic::<u64>(8, 3);
        let mut source = Source { next: 0, end: 5 };
        tap_end.copy(|e| source.take(e), || true).unwrap();
        drop(tap_end);
        assert_eq!(drained(&writer_end), (vec![0, 1, 2, 3, 4], Open::Yes));
        assert_eq!(drained(&writer_end), (vec![], Open::Closed));
    }

    #[test]
    fn a_drain_hands_what_was_queued_when_it_began() {
        let (mut tap_end, writer_end) = topic::<u64>(8, 3);
        let mut source = Source { next: 0, end: 3 };
        tap_end.copy(|e| source.take(e), || true).unwrap();
        let mut more = Source { next: 3, end: 6 };
        let mut seen = Vec::new();
        writer_end.drain(|h, _| {
            seen.push(*h);
            tap_end.copy(|e| more.take(e), || true).unwrap();
        });
        assert_eq!(seen, vec![0, 1, 2]);
        assert_eq!(drained(&writer_end).0, vec![3, 4, 5]);
    }

    #[test]
    fn a_gone_writer_is_an_error_not_a_silent_loss() {
        let (mut tap_end, writer_end) = topic::<u64>(2, 3);
        let mut source = Source { next: 0, end: 5 };
        drop(writer_end);
        assert_eq!(tap_end.copy(|e| source.take(e), || true), Err(WriterGone));
    }

    #[test]
    fn neither_end_allocates_once_made() {
        let (mut tap_end, writer_end) = topic::<u64>(16, 3);
        let mut source = Source {
            next: 0,
            end: 10_000,
        };
        let (allocations, seen) = bus::alloc_count::count(|| {
            let mut seen = 0u64;
            while source.next < source.end {
                tap_end.copy(|e| source.take(e), || true).unwrap();
                writer_end.drain(|h, _| seen += h);
            }
            seen
        });
        assert_eq!(seen, (0..10_000).sum::<u64>());
        assert_eq!(allocations, 0);
    }
}
