//! A bare iceoryx2 listener as an input the runtime waits on, for a process
//! woken by event services it holds no subscriber of: the link, on the
//! crossing topics' events and on its tunnel's wake (a `local_threadsafe`
//! service). There is no queue to look at, so a polling wait never sees such
//! an input before its notification ([`Inlet::has_samples`] is false).

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::SynchronousMultiplexing;
use iceoryx2::service::Service;

use crate::ports::{Inlet, Notification};

impl<S: Service> Inlet for Listener<S>
where
    Listener<S>: SynchronousMultiplexing,
{
    fn listener(&self) -> &dyn Notification {
        self
    }

    fn has_samples(&self) -> bool {
        false
    }
}
