//! The WebSocket server: the SDK's, on a runtime of one worker thread made
//! here (it inherits the observer's scheduling, below every stage), with a
//! per-client backlog whose oldest messages go when a client is slow, and
//! are counted ([`Server::dropped`]).

use std::net::SocketAddr;
use std::sync::Arc;

use anyhow::Context as _;
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};

/// Messages queued per client before the oldest are dropped: a second of
/// state, tracking, trace and command messages at 1 kHz would be 6 000;
/// this holds about half a second of everything, or 1.3 s of the scene alone.
pub const BACKLOG: usize = 4096;

/// A running server and the runtime it runs on.
pub struct Server {
    pub ctx: Arc<Context>,
    handle: Option<WebSocketServerHandle>,
    runtime: Option<tokio::runtime::Runtime>,
    pub addr: SocketAddr,
}

impl Server {
    /// Listens on `addr` (port 0: any free one; [`Server::addr`] says which).
    ///
    /// # Errors
    /// The runtime cannot start, or the address cannot be bound (taken,
    /// not this host's): one line naming it.
    pub fn start(addr: SocketAddr, name: &str) -> anyhow::Result<Self> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("live-server")
            .enable_all()
            .build()
            .context("the live server's runtime")?;
        let ctx = Context::new();
        let handle = WebSocketServer::new()
            .name(name)
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(BACKLOG)
            .context(&ctx)
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|e| anyhow::anyhow!("the live server cannot listen on {addr}: {e}"))?;
        let bound = SocketAddr::new(addr.ip(), handle.port());
        Ok(Server {
            ctx,
            handle: Some(handle),
            runtime: Some(runtime),
            addr: bound,
        })
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.handle
            .as_ref()
            .map_or(0, WebSocketServerHandle::client_count)
    }

    /// Messages dropped so far, oldest first, because a client read too
    /// slowly (its queue of [`BACKLOG`] was full), over all clients. The
    /// count is the vendored SDK's patch (vendor/README.md).
    pub fn dropped(&self) -> u64 {
        self.handle
            .as_ref()
            .map_or(0, WebSocketServerHandle::dropped_messages)
    }

    /// Closes every connection, then the runtime.
    pub fn stop(&mut self) {
        if let Some(handle) = self.handle.take() {
            let shutdown = handle.stop();
            if let Some(rt) = &self.runtime {
                let _guard = rt.enter();
                shutdown.detach_all();
            }
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(std::time::Duration::from_millis(500));
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop();
    }
}
