//! The ports a stage holds: an outlet (publisher + notifier) that loans a
//! sample to compute into in place and sends it, and an inlet (subscriber +
//! listener) that hands every pending sample over in place. Made by the topic
//! factories in [`crate::topics`].

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;

use crate::error::BusError;
use crate::messages::SetpointMsg;

/// Publisher + notifier of one slice topic.
pub struct SliceOutlet<H: std::fmt::Debug + ZeroCopySend + Default + Copy + 'static> {
    pub(crate) service: String,
    pub(crate) publisher: Publisher<ipc::Service, [f64], H>,
    pub(crate) notifier: Notifier<ipc::Service>,
}

impl<H: std::fmt::Debug + ZeroCopySend + Default + Copy + 'static> SliceOutlet<H> {
    /// Loans a sample of `len` values to compute into in place: write every
    /// value through [`SliceLoan::payload_mut`], then send it with its
    /// header. Dropping the loan unsent returns it to the pool.
    ///
    /// # Errors
    /// [`BusError::Send`] when no sample can be loaned.
    pub fn loan(&self, len: usize) -> Result<SliceLoan<'_, H>, BusError> {
        let mut sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| self.send_error(format!("{e:?}")))?;
        *sample.user_header_mut() = H::default();
        // Debug builds poison the payload: a value a stage forgot to write
        // arrives as NaN, which every receiver drops and counts.
        #[cfg(debug_assertions)]
        for v in sample.payload_mut() {
            v.write(f64::NAN);
        }
        // SAFETY: the payload lies in a shared-memory segment the kernel
        // zero-filled when it was created, and that has held nothing but f64
        // values since; f64 has no invalid bit pattern, so every byte already
        // is a valid f64. Stages write every value before they read any.
        let sample = unsafe { sample.assume_init() };
        Ok(SliceLoan {
            outlet: self,
            sample,
        })
    }

    /// Loans a sample of `len` values, lets `fill` write every value and
    /// return the header, sends, notifies.
    ///
    /// # Errors
    /// [`BusError::Send`] when loaning or sending fails.
    pub fn send(&self, len: usize, fill: impl FnOnce(&mut [f64]) -> H) -> Result<(), BusError> {
        let mut loan = self.loan(len)?;
        let header = fill(loan.payload_mut());
        loan.send(header)
    }

    /// Loans a sample of `len` values into `held` ahead of its cycle, if
    /// none is held (a failed loan leaves `held` empty: the cycle loans then).
    pub fn loan_ahead<'a>(&'a self, held: &mut Option<SliceLoan<'a, H>>, len: usize) {
        if held.is_none() {
            *held = self.loan(len).ok();
        }
    }

    /// The sample [`SliceOutlet::loan_ahead`] put in `held`, or a new one.
    ///
    /// # Errors
    /// [`BusError::Send`] when loaning fails.
    pub fn held_or_loan<'a>(
        &'a self,
        held: &mut Option<SliceLoan<'a, H>>,
        len: usize,
    ) -> Result<SliceLoan<'a, H>, BusError> {
        match held.take() {
            Some(loan) => Ok(loan),
            None => self.loan(len),
        }
    }

    /// Like [`SliceOutlet::send`] without the notification: subscribers that
    /// poll see the sample at once, blocked ones at the next [`SliceOutlet::notify`].
    ///
    /// # Errors
    /// [`BusError::Send`] when loaning or sending fails.
    pub fn send_quietly(
        &self,
        len: usize,
        fill: impl FnOnce(&mut [f64]) -> H,
    ) -> Result<(), BusError> {
        let mut loan = self.loan(len)?;
        let header = fill(loan.payload_mut());
        loan.send_quietly(header)
    }

    /// Wakes the subscribers that block: one syscall per listener.
    ///
    /// # Errors
    /// [`BusError::Send`] when notifying fails.
    pub fn notify(&self) -> Result<(), BusError> {
        self.notifier
            .notify()
            .map_err(|e| self.send_error(format!("notify: {e:?}")))?;
        Ok(())
    }

    fn send_error(&self, reason: String) -> BusError {
        BusError::Send {
            service: self.service.clone(),
            reason,
        }
    }
}

/// A sample loaned from a [`SliceOutlet`]: the stage computes its payload in
/// place, in shared memory, and sends it with the header.
pub struct SliceLoan<'a, H: std::fmt::Debug + ZeroCopySend + Default + Copy + 'static> {
    pub(crate) outlet: &'a SliceOutlet<H>,
    pub(crate) sample: SampleMut<ipc::Service, [f64], H>,
}

impl<H: std::fmt::Debug + ZeroCopySend + Default + Copy + 'static> SliceLoan<'_, H> {
    /// The payload, in shared memory: write every value.
    pub fn payload_mut(&mut self) -> &mut [f64] {
        self.sample.payload_mut()
    }

    /// The payload as written so far.
    pub fn payload(&self) -> &[f64] {
        self.sample.payload()
    }

    /// Sends with `header` and notifies the subscribers.
    ///
    /// # Errors
    /// [`BusError::Send`] when sending or notifying fails.
    pub fn send(self, header: H) -> Result<(), BusError> {
        let outlet = self.outlet;
        self.send_quietly(header)?;
        outlet.notify()
    }

    /// Sends with `header`, without the notification.
    ///
    /// # Errors
    /// [`BusError::Send`] when sending fails.
    pub fn send_quietly(mut self, header: H) -> Result<(), BusError> {
        *self.sample.user_header_mut() = header;
        self.sample
            .send()
            .map_err(|e| self.outlet.send_error(format!("{e:?}")))?;
        Ok(())
    }
}

/// What a WaitSet waits on for an input: a listener of any iceoryx2 service
/// kind (a topic's `ipc` one, or the link's `local_threadsafe` tunnel wake).
pub trait Notification: SynchronousMultiplexing + std::fmt::Debug {}

impl<T: SynchronousMultiplexing + std::fmt::Debug + ?Sized> Notification for T {}

/// An input a stage waits on: its listener for the WaitSet, and a look at
/// the subscriber's queue, which a polling wait reads without a syscall (the
/// publisher's notify comes after its send, one syscall per listener).
pub trait Inlet {
    fn listener(&self) -> &dyn Notification;
    /// Whether a sample is waiting (false if the queue cannot be read).
    fn has_samples(&self) -> bool;
}

impl<H: std::fmt::Debug + ZeroCopySend + 'static> Inlet for SliceInlet<H> {
    fn listener(&self) -> &dyn Notification {
        &self.listener
    }
    fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }
}

impl Inlet for SetpointInlet {
    fn listener(&self) -> &dyn Notification {
        &self.listener
    }
    fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }
}

/// Subscriber + listener of one slice topic.
pub struct SliceInlet<H: std::fmt::Debug + ZeroCopySend + 'static> {
    pub listener: Listener<ipc::Service>,
    pub(crate) subscriber: Subscriber<ipc::Service, [f64], H>,
}

impl<H: std::fmt::Debug + ZeroCopySend + 'static> SliceInlet<H> {
    /// Drains pending events and hands every pending sample to `each`, oldest first.
    /// Returns how many samples there were.
    pub fn drain(&self, each: impl FnMut(&H, &[f64])) -> usize {
        let _ = self.listener.try_wait(|_| {});
        self.drain_queue(each)
    }

    /// Hands every pending sample to `each`, oldest first, and leaves the
    /// events: no syscall, for a stage that saw the samples by polling. The
    /// events wake it once more, and a [`SliceInlet::drain`] then clears them.
    pub fn drain_queue(&self, mut each: impl FnMut(&H, &[f64])) -> usize {
        let mut count = 0;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            each(sample.user_header(), sample.payload());
            count += 1;
        }
        count
    }
}

/// Publisher + notifier of a topic whose payload is one fixed struct.
pub struct StructOutlet<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> {
    pub(crate) service: String,
    pub(crate) publisher: Publisher<ipc::Service, T, ()>,
    pub(crate) notifier: Notifier<ipc::Service>,
}

/// The setpoint topic's outlet.
pub type SetpointOutlet = StructOutlet<SetpointMsg>;

impl<T: std::fmt::Debug + ZeroCopySend + Copy + 'static> StructOutlet<T> {
    /// # Errors
    /// [`BusError::Send`] when sending fails.
    pub fn send(&self, msg: T) -> Result<(), BusError> {
        let err = |reason: String| BusError::Send {
            service: self.service.clone(),
            reason,
        };
        self.publisher
            .send_copy(msg)
            .map_err(|e| err(format!("{e:?}")))?;
        self.notifier
            .notify()
            .map_err(|e| err(format!("notify: {e:?}")))?;
        Ok(())
    }
}

/// Subscriber + listener of the setpoint topic.
pub struct SetpointInlet {
    pub listener: Listener<ipc::Service>,
    pub(crate) subscriber: Subscriber<ipc::Service, SetpointMsg, ()>,
}

impl SetpointInlet {
    /// Drains events and samples; hands each to `each`, oldest first.
    pub fn drain(&self, mut each: impl FnMut(&SetpointMsg)) -> usize {
        let _ = self.listener.try_wait(|_| {});
        let mut count = 0;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            each(sample.payload());
            count += 1;
        }
        count
    }
}

/// An observer's subscriber of one slice topic: no listener, read by polling.
pub struct SliceTap<H: std::fmt::Debug + ZeroCopySend + 'static> {
    pub(crate) subscriber: Subscriber<ipc::Service, [f64], H>,
}

impl<H: std::fmt::Debug + ZeroCopySend + 'static> SliceTap<H> {
    /// Hands every pending sample to `each`, oldest first; returns how many.
    pub fn drain(&self, mut each: impl FnMut(&H, &[f64])) -> usize {
        let mut count = 0;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            each(sample.user_header(), sample.payload());
            count += 1;
        }
        count
    }

    /// Whether a sample is pending (a failed look is none).
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    /// Hands the oldest pending sample to `each`, if there is one; whether
    /// there was. For a reader that must know it has room before it takes a
    /// sample off the tap's buffer.
    pub fn take_one(&self, each: impl FnOnce(&H, &[f64])) -> bool {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                each(sample.user_header(), sample.payload());
                true
            }
            _ => false,
        }
    }
}

/// An observer's subscriber of a fixed-struct topic.
pub struct StructTap<T: std::fmt::Debug + ZeroCopySend + 'static> {
    pub(crate) subscriber: Subscriber<ipc::Service, T, ()>,
}

impl<T: std::fmt::Debug + ZeroCopySend + 'static> StructTap<T> {
    /// Hands every pending message to `each`, oldest first; returns how many.
    pub fn drain(&self, mut each: impl FnMut(&T)) -> usize {
        let mut count = 0;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            each(sample.payload());
            count += 1;
        }
        count
    }

    /// Whether a message is pending (a failed look is none).
    pub fn has_samples(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }

    /// Hands the oldest pending message to `each`, if there is one; whether
    /// there was (see [`SliceTap::take_one`]).
    pub fn take_one(&self, each: impl FnOnce(&T)) -> bool {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                each(sample.payload());
                true
            }
            _ => false,
        }
    }
}
