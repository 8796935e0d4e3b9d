//! The live view: the flight log's messages served over the Foxglove WebSocket protocol while
//! the run flies (`quadsim-recorder --live ADDR`, `launch.sh --live`).
//!
//! The file stays the reference: the recorder writes every message to `flight.mcap` with our own
//! MCAP writer, and a [`Tap`] on that writer hands each message, as written (same topic, same
//! schema, same bytes), to the live view. The tap runs on the recorder's thread and never waits:
//! it decimates ([`Decimation`]), copies the message into a bounded queue, and counts a drop when
//! the queue is full ([`LiveCounts`]). A thread of its own (`live`) takes the queue and logs
//! each message on a raw channel of the Foxglove SDK's WebSocket server (its tokio threads do the
//! sending; each client has its own queue of the SDK's, which drops the oldest messages of a
//! client that does not read: that client sees the gaps in the messages' `seq`, the file loses
//! nothing).
//!
//! What a client gets:
//! * [`Rate::Decimated`] topics (per-tick and reference topics) every `every`-th sample by
//!   sequence number, e.g. 100 Hz of the 1 kHz states with `every` = 10;
//! * [`Rate::Every`] topics (`/quadsim/gap`, `/scene/fleet`, already decimated in the file) all;
//! * [`Rate::Latched`] topics (the run description, the scene, the trees, the reference path)
//!   all, and again to each client that subscribes later, so that a client that connects late,
//!   or leaves and comes back, still sees the scene.
//!
//! The server advertises the `time` capability and broadcasts the simulated time of the states
//! it forwards (at most every 10 ms of it), the clock of every message's log time.

use flightlog::{topics, ChannelInfo, Tap};
use foxglove::websocket::{Capability, ChannelView, Client, ServerListener};
use foxglove::{ChannelId, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;

/// Errors of the live view.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("--live '{addr}' is not an address: give IP:PORT, e.g. 127.0.0.1:8765 ({reason})")]
    Address { addr: String, reason: String },
    #[error("--live-every {0} is invalid: give a whole number of ticks >= 1 (1: every sample)")]
    Every(u64),
    #[error("the live view could not listen on {addr}: {source}")]
    Start {
        addr: SocketAddr,
        source: foxglove::FoxgloveError,
    },
    #[error("the live view could not start its thread: {0}")]
    Thread(std::io::Error),
}

/// Parses the address of `--live`: `IP:PORT` (port 0: any free port).
pub fn parse_address(addr: &str) -> Result<SocketAddr, LiveError> {
    addr.parse()
        .map_err(|e: std::net::AddrParseError| LiveError::Address {
            addr: addr.to_string(),
            reason: e.to_string(),
        })
}

/// How a topic reaches the live view (the report's type).
pub use shared_types::report::recorder::LiveRate as Rate;

/// How `topic` reaches the live view.
pub fn rate(topic: &str) -> Rate {
    match topic {
        topics::RUN | topics::SCENE | topics::TREES | topics::PATH => Rate::Latched,
        topics::STATE
        | topics::TF
        | topics::COMMAND
        | topics::TRACKING_ERROR
        | topics::CYCLE
        | topics::REFERENCE
        | topics::FLEET_STATE
        | topics::FLEET_COMMAND
        | topics::FLEET_CYCLE
        | topics::SENSORS
        | topics::ESTIMATE
        | topics::ESTIMATE_STATUS => Rate::Decimated,
        _ => Rate::Every,
    }
}

/// The live view's decimation: which messages of the file go to the live view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decimation {
    every: u64,
}

impl Decimation {
    /// Every `every`-th sample of the decimated topics (1: all).
    pub fn new(every: u64) -> Result<Self, LiveError> {
        if every == 0 {
            return Err(LiveError::Every(every));
        }
        Ok(Self { every })
    }

    pub fn every(&self) -> u64 {
        self.every
    }

    /// Whether the message `sequence` of `topic` goes to the live view.
    pub fn passes(&self, topic: &str, sequence: u64) -> bool {
        match rate(topic) {
            Rate::Decimated => sequence.is_multiple_of(self.every),
            Rate::Every | Rate::Latched => true,
        }
    }
}

/// Most channel ids of a log (the single-vehicle log has 12 channels, a fleet log 16, and the
/// estimation topics 3 more).
const MAX_CHANNELS: usize = 32;

/// What the live view did, per topic: messages queued for the clients, and messages dropped
/// because the live thread had not taken the previous ones (the file has them all).
#[derive(Debug, Default)]
pub struct LiveCounts {
    queued: [AtomicU64; MAX_CHANNELS],
    dropped: [AtomicU64; MAX_CHANNELS],
    /// Messages of a channel id the live view does not know (none expected).
    unknown: AtomicU64,
    clients: AtomicUsize,
    connections: AtomicU64,
    topics: Mutex<BTreeMap<u16, &'static str>>,
}

/// One topic's counts, and the live view's part of the recorder's report (the report's types).
pub use shared_types::report::recorder::{Live as LiveReport, LiveTopic as TopicCounts};

impl LiveCounts {
    fn report(&self, address: String, every: u64) -> LiveReport {
        let names = self.topics.lock().unwrap_or_else(PoisonError::into_inner);
        let mut topics = BTreeMap::new();
        let mut dropped = 0;
        for (&id, &topic) in names.iter() {
            let i = usize::from(id);
            let c = TopicCounts {
                queued: self.queued[i].load(Ordering::Relaxed),
                dropped: self.dropped[i].load(Ordering::Relaxed),
                rate: rate(topic),
            };
            dropped += c.dropped;
            topics.insert(topic.to_string(), c);
        }
        dropped += self.unknown.load(Ordering::Relaxed);
        LiveReport {
            address,
            every,
            connections: self.connections.load(Ordering::Relaxed),
            dropped,
            topics,
        }
    }
}

/// A message on its way from the recorder's thread to the live thread.
struct Item {
    channel: Arc<RawChannel>,
    topic: &'static str,
    sequence: u64,
    log_time: u64,
    data: Vec<u8>,
}

/// The latched messages of the current file, sent again to each new subscriber.
#[derive(Default)]
struct Latched {
    /// By channel id: (sequence, log time, bytes), the latest per sequence.
    messages: HashMap<ChannelId, BTreeMap<u64, (u64, Vec<u8>)>>,
    channels: HashMap<ChannelId, Arc<RawChannel>>,
}

/// Sends the latched messages to each client that subscribes to their channel.
struct Listener {
    latched: Arc<Mutex<Latched>>,
    counts: Arc<LiveCounts>,
}

impl ServerListener for Listener {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        let latched = self.latched.lock().unwrap_or_else(PoisonError::into_inner);
        let id = channel.id();
        let (Some(raw), Some(messages)) = (latched.channels.get(&id), latched.messages.get(&id))
        else {
            return;
        };
        for (log_time, data) in messages.values() {
            raw.log_with_meta_to_sink(
                data,
                PartialMetadata::with_log_time(*log_time),
                client.sink_id(),
            );
        }
    }

    fn on_client_connect(&self) {
        self.counts.clients.fetch_add(1, Ordering::Relaxed);
        self.counts.connections.fetch_add(1, Ordering::Relaxed);
    }

    fn on_client_disconnect(&self) {
        self.counts.clients.fetch_sub(1, Ordering::Relaxed);
    }
}

/// The flight log's [`Tap`] of the live view: decimates and queues, never waits.
pub struct LiveTap {
    context: Arc<Context>,
    decimation: Decimation,
    /// By the file's channel id.
    channels: Vec<Option<(Arc<RawChannel>, &'static str)>>,
    /// By topic, so that every segment's channels map to the same live channel.
    by_topic: HashMap<&'static str, Arc<RawChannel>>,
    queue: SyncSender<Item>,
    counts: Arc<LiveCounts>,
}

impl Tap for LiveTap {
    fn channels(&mut self, channels: &[ChannelInfo]) {
        self.channels = vec![None; MAX_CHANNELS];
        let mut names = self
            .counts
            .topics
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        for info in channels {
            let i = usize::from(info.id);
            if i >= MAX_CHANNELS {
                continue;
            }
            let raw = match self.by_topic.get(info.topic) {
                Some(raw) => raw.clone(),
                None => {
                    let built = self
                        .context
                        .channel_builder(info.topic)
                        .message_encoding(info.message_encoding)
                        .schema(Schema::new(
                            info.schema_name,
                            info.schema_encoding,
                            info.schema,
                        ))
                        .build_raw();
                    match built {
                        Ok(raw) => {
                            self.by_topic.insert(info.topic, raw.clone());
                            raw
                        }
                        // The topic is not served live (counted as unknown when written).
                        Err(e) => {
                            eprintln!(
                                "quadsim-recorder: warning: live view: channel {}: {e}",
                                info.topic
                            );
                            continue;
                        }
                    }
                }
            };
            names.insert(info.id, info.topic);
            self.channels[i] = Some((raw, info.topic));
        }
    }

    fn message(&mut self, channel: u16, sequence: u64, log_time: u64, data: &[u8]) {
        let i = usize::from(channel);
        let Some(Some((raw, topic))) = self.channels.get(i) else {
            self.counts.unknown.fetch_add(1, Ordering::Relaxed);
            return;
        };
        let latched = rate(topic) == Rate::Latched;
        // Nobody listens: nothing to send (latched messages are kept for later subscribers).
        if !latched && !raw.has_sinks() {
            return;
        }
        if !self.decimation.passes(topic, sequence) {
            return;
        }
        let item = Item {
            channel: raw.clone(),
            topic,
            sequence,
            log_time,
            data: data.to_vec(),
        };
        match self.queue.try_send(item) {
            Ok(()) => self.counts.queued[i].fetch_add(1, Ordering::Relaxed),
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.counts.dropped[i].fetch_add(1, Ordering::Relaxed)
            }
        };
    }
}

/// Messages the live thread may be behind by before the tap drops (about 1 s of a 1 kHz run at
/// full rate: five per-tick topics).
pub const QUEUE: usize = 8192;
/// Messages a client may be behind by before the SDK drops its oldest (per client).
pub const CLIENT_BACKLOG: usize = 4096;

/// The server broadcasts the simulated time at most this often (ns of simulated time).
const CLOCK_NS: u64 = 10_000_000;

/// The live view's server, its thread and its counts. [`LiveServer::tap`] goes to the flight
/// log; [`LiveServer::finish`] ends it after the log is finished.
pub struct LiveServer {
    address: SocketAddr,
    every: u64,
    counts: Arc<LiveCounts>,
    thread: JoinHandle<()>,
    tap: Option<LiveTap>,
}

impl LiveServer {
    /// Listens on `address` and starts the live thread; the SDK's tokio threads and the live
    /// thread inherit the calling thread's CPU affinity and scheduling.
    pub fn start(address: SocketAddr, decimation: Decimation) -> Result<Self, LiveError> {
        let context = Context::new();
        let counts = Arc::new(LiveCounts::default());
        let latched = Arc::new(Mutex::new(Latched::default()));
        let listener = Arc::new(Listener {
            latched: latched.clone(),
            counts: counts.clone(),
        });
        let server = WebSocketServer::new()
            .name(concat!("quadsim ", env!("CARGO_PKG_VERSION")))
            .bind(address.ip().to_string(), address.port())
            .capabilities([Capability::Time])
            .message_backlog_size(CLIENT_BACKLOG)
            .listener(listener)
            .context(&context)
            .start_blocking()
            .map_err(|source| LiveError::Start {
                addr: address,
                source,
            })?;
        let address = SocketAddr::new(address.ip(), server.port());
        let (queue, items) = sync_channel(QUEUE);
        let thread = std::thread::Builder::new()
            .name("live".into())
            .spawn(move || {
                forward(items, &latched, |t| server.broadcast_time(t));
                // Clients still connected are cut off (a client that never reads would hold a
                // graceful close forever).
                drop(server.stop());
            })
            .map_err(LiveError::Thread)?;
        let tap = LiveTap {
            context,
            decimation,
            channels: vec![None; MAX_CHANNELS],
            by_topic: HashMap::new(),
            queue,
            counts: counts.clone(),
        };
        Ok(Self {
            address,
            every: decimation.every(),
            counts,
            thread,
            tap: Some(tap),
        })
    }

    /// The address it listens on (the port chosen when 0 was asked).
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// The flight log's tap (once).
    pub fn tap(&mut self) -> Option<Box<dyn Tap>> {
        self.tap.take().map(|t| Box::new(t) as Box<dyn Tap>)
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.counts.clients.load(Ordering::Relaxed)
    }

    /// Waits for the live thread to send what is queued (the flight log, which owns the tap,
    /// must be finished first), stops the server and returns the counts.
    pub fn finish(mut self) -> LiveReport {
        drop(self.tap.take());
        let _ = self.thread.join();
        self.counts
            .report(format!("ws://{}", self.address), self.every)
    }
}

/// The live thread: logs each queued message on its live channel until the tap is gone.
fn forward(items: Receiver<Item>, latched: &Mutex<Latched>, mut clock: impl FnMut(u64)) {
    let mut last_clock = None::<u64>;
    for item in items {
        let meta = PartialMetadata::with_log_time(item.log_time);
        item.channel.log_with_meta(&item.data, meta);
        match item.topic {
            topics::STATE | topics::FLEET_STATE
                if last_clock.is_none_or(|t| item.log_time >= t + CLOCK_NS) =>
            {
                clock(item.log_time);
                last_clock = Some(item.log_time);
            }
            topic if rate(topic) == Rate::Latched => {
                let mut l = latched.lock().unwrap_or_else(PoisonError::into_inner);
                // A new file (segment) starts with its run description: its scene replaces the
                // previous file's.
                if topic == topics::RUN {
                    l.messages.clear();
                }
                let id = item.channel.id();
                l.channels.insert(id, item.channel.clone());
                l.messages
                    .entry(id)
                    .or_default()
                    .insert(item.sequence, (item.log_time, item.data));
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_tick_topics_are_decimated_the_scene_is_latched_and_the_rest_passes() {
        let d = Decimation::new(10).unwrap();
        for topic in [
            topics::STATE,
            topics::TF,
            topics::COMMAND,
            topics::FLEET_STATE,
            topics::SENSORS,
            topics::ESTIMATE,
            topics::ESTIMATE_STATUS,
        ] {
            assert!(d.passes(topic, 0));
            assert!(!d.passes(topic, 1));
            assert!(!d.passes(topic, 9));
            assert!(d.passes(topic, 20));
        }
        for topic in [topics::GAP, topics::SCENE_FLEET, topics::TREES, topics::RUN] {
            assert!((0..20).all(|s| d.passes(topic, s)), "{topic}");
        }
        assert_eq!(rate(topics::PATH), Rate::Latched);
        let all = Decimation::new(1).unwrap();
        assert!((0..100).all(|s| all.passes(topics::STATE, s)));
        assert!(matches!(Decimation::new(0), Err(LiveError::Every(0))));
    }

    #[test]
    fn an_address_needs_ip_and_port() {
        assert_eq!(
            parse_address("127.0.0.1:8765").unwrap(),
            "127.0.0.1:8765".parse::<SocketAddr>().unwrap()
        );
        let e = parse_address("localhost").unwrap_err().to_string();
        assert!(e.contains("'localhost'") && e.contains("IP:PORT"), "{e}");
    }
}
