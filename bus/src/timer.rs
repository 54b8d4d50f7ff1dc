//! A periodic timer a WaitSet can wait on.
//!
//! The WaitSet's own intervals and deadlines are epoll timeouts, rounded up to
//! whole milliseconds: too coarse for a 1 kHz clock. A timerfd with an absolute
//! schedule wakes on time, and reports how many periods passed, so a late wake-up
//! is caught up rather than silently lost.

use std::time::{Duration, Instant};

use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};

/// A CLOCK_MONOTONIC timerfd firing every period, starting one period from now.
#[derive(Debug)]
pub struct PeriodicTimer {
    fd: FileDescriptor,
    /// (first expiry, period) of a periodic timer: the kernel keeps this
    /// absolute schedule, so the next expiry can be computed without a syscall.
    schedule: Option<(Instant, Duration)>,
}

impl PeriodicTimer {
    /// # Errors
    /// The OS error from `timerfd_create` / `timerfd_settime`.
    pub fn new(period: Duration) -> std::io::Result<Self> {
        let mut timer = Self::disarmed()?;
        let start = Instant::now();
        timer.set(period, period)?;
        timer.schedule = (!period.is_zero()).then_some((start + period, period));
        Ok(timer)
    }

    /// A timer that does not fire until [`PeriodicTimer::fire_in`].
    ///
    /// # Errors
    /// The OS error from `timerfd_create`.
    pub fn disarmed() -> std::io::Result<Self> {
        // SAFETY: plain syscalls; the fd is owned by `FileDescriptor` and closed on drop.
        let raw = unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        };
        if raw < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let fd = FileDescriptor::new(raw)
            .ok_or_else(|| std::io::Error::other("timerfd is not a valid descriptor"))?;
        Ok(Self { fd, schedule: None })
    }

    /// Fires once, `after` from now (at least 1 ns: zero would disarm it).
    ///
    /// # Errors
    /// The OS error from `timerfd_settime`.
    pub fn fire_in(&self, after: Duration) -> std::io::Result<()> {
        self.set(after.max(Duration::from_nanos(1)), Duration::ZERO)
    }

    fn set(&self, first: Duration, period: Duration) -> std::io::Result<()> {
        let spec = |d: Duration| libc::timespec {
            tv_sec: d.as_secs() as libc::time_t,
            tv_nsec: d.subsec_nanos() as libc::c_long,
        };
        let value = libc::itimerspec {
            it_interval: spec(period),
            it_value: spec(first),
        };
        // SAFETY: `value` outlives the call; no old value is requested.
        let fd = unsafe { self.fd.native_handle() };
        if unsafe { libc::timerfd_settime(fd, 0, &value, std::ptr::null_mut()) } < 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(())
    }

    /// The first expiry of a periodic timer after `now` (None: not periodic).
    /// Taken just before the kernel's own, whose clock read comes a little
    /// after the one `new` made: a poller on it waits the difference.
    pub fn next_expiry(&self, now: Instant) -> Option<Instant> {
        let (first, period) = self.schedule?;
        if now < first {
            return Some(first);
        }
        let periods = (now - first).as_nanos() / period.as_nanos() + 1;
        Some(first + period * u32::try_from(periods).ok()?)
    }

    /// Periods that have elapsed since the last call (0 if none).
    pub fn expirations(&self) -> u64 {
        let mut count: u64 = 0;
        // SAFETY: reads exactly 8 bytes into `count`; non-blocking fd.
        let got = unsafe {
            libc::read(
                self.fd.native_handle(),
                (&mut count as *mut u64).cast(),
                std::mem::size_of::<u64>(),
            )
        };
        if got == 8 {
            count
        } else {
            0
        }
    }
}

impl FileDescriptorBased for PeriodicTimer {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for PeriodicTimer {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_next_expiry_follows_the_kernels_schedule() {
        let period = Duration::from_millis(2);
        let before = Instant::now();
        let t = PeriodicTimer::new(period).unwrap();
        let after = Instant::now();
        let (first, p) = t.schedule.unwrap();
        assert_eq!(p, period);
        assert!(first >= before + period && first <= after + period);
        assert_eq!(t.next_expiry(before), Some(first));
        assert_eq!(t.next_expiry(first), Some(first + period), "strictly after");
        assert_eq!(
            t.next_expiry(first + period * 5 / 2),
            Some(first + period * 3)
        );
        assert_eq!(PeriodicTimer::disarmed().unwrap().next_expiry(after), None);
        // The kernel fires on that schedule: by a period after the first
        // expiry, at least one has passed.
        std::thread::sleep((first + period).saturating_duration_since(Instant::now()));
        std::thread::sleep(Duration::from_millis(1));
        assert!(t.expirations() >= 1);
    }
}
