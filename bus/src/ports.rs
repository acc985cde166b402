//! Opening the pipeline's ports: a `Bus` is one iceoryx2 node in an isolated namespace; its
//! publishers notify an event service after every send, its subscribers expose the listener to
//! attach to a WaitSet and drain to the latest value.

use crate::error::{BusError, fail};
use crate::payload::{GuardHeader, PlanHeader, PlanSegment};
use crate::topics::Topic;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use std::fmt::Debug;

/// Longest plan the plan service carries.
pub const MAX_PLAN_SEGMENTS: usize = 4096;
/// Most control values a guard profile carries (64 around the boundary × 1024 times).
pub const MAX_GUARD_VALUES: usize = 64 * 1024;

/// Event id for "new data".
pub(crate) const DATA: EventId = EventId::new(1);

macro_rules! tri {
    ($e:expr, $what:expr) => {
        $e.map_err(|e| fail($what)(&e))?
    };
}

/// Checks a namespace: 1–40 of `[a-z0-9_-]`.
pub fn check_namespace(ns: &str) -> Result<(), BusError> {
    if ns.is_empty()
        || ns.len() > 40
        || !ns
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-' || b == b'_')
    {
        return Err(BusError {
            what: format!("namespace {ns:?}"),
            detail: "use 1 to 40 characters of a-z, 0-9, '-' and '_'".into(),
        });
    }
    Ok(())
}

/// 32-bit FNV-1a of the namespace, hex: keeps iceoryx2's socket paths short (Unix socket paths
/// have a 108-byte limit) whatever the namespace's length.
fn tag(ns: &str) -> String {
    let h = ns.bytes().fold(0x811c_9dc5u32, |h, b| {
        (h ^ b as u32).wrapping_mul(0x0100_0193)
    });
    format!("{h:08x}")
}

/// The namespace's iceoryx2 root directory.
pub fn root_dir(ns: &str) -> String {
    format!("{}/{}/", crate::root::ROOT, tag(ns))
}

/// The namespace's iceoryx2 file prefix (also on its shared-memory objects).
pub fn prefix(ns: &str) -> String {
    format!("pm{}_", tag(ns))
}

/// The iceoryx2 configuration of a namespace: its own root path and file prefix, so that
/// namespaces (several labs, parallel tests) share nothing, not even node lists.
pub fn config(ns: &str) -> Result<Config, BusError> {
    check_namespace(ns)?;
    crate::root::prepare(ns, std::path::Path::new(&root_dir(ns)))?;
    let mut cfg = Config::default();
    cfg.global.prefix = tri!(FileName::new(prefix(ns).as_bytes()), "namespace prefix");
    cfg.global.set_root_path(&tri!(
        Path::new(root_dir(ns).as_bytes()),
        "namespace root path"
    ));
    Ok(cfg)
}

/// One process's connection to the bus.
pub struct Bus {
    node: Node<ipc::Service>,
    namespace: String,
}

/// A publisher that wakes its subscribers.
pub struct Publisher<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

/// A subscriber with the listener its WaitSet waits on.
pub struct Subscriber<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
}

/// A header and a slice in one sample: the plan (header + segments), the guard profile
/// (header + control values).
pub trait Sliced: Debug + ZeroCopySend + Copy + Default + 'static {
    /// The slice's element.
    type Item: Debug + ZeroCopySend + Copy + 'static;
    /// Its topic.
    const TOPIC: Topic;
    /// Most elements a sample carries.
    const MAX_LEN: usize;
    /// The header of a sample of `len` elements (the header records its count).
    fn with_len(self, len: usize) -> Self;
}

impl Sliced for PlanHeader {
    type Item = PlanSegment;
    const TOPIC: Topic = Topic::Plan;
    const MAX_LEN: usize = MAX_PLAN_SEGMENTS;
    fn with_len(self, len: usize) -> Self {
        PlanHeader {
            segment_count: len as u32,
            ..self
        }
    }
}

impl Sliced for GuardHeader {
    type Item = f32;
    const TOPIC: Topic = Topic::Guard;
    const MAX_LEN: usize = MAX_GUARD_VALUES;
    fn with_len(self, len: usize) -> Self {
        GuardHeader {
            value_count: len as u32,
            ..self
        }
    }
}

/// The publisher of a [`Sliced`] topic.
pub struct SlicePublisher<H: Sliced> {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [H::Item], H>,
    notifier: Notifier<ipc::Service>,
}

/// The subscriber of a [`Sliced`] topic (receives the current sample at once, from history).
pub struct SliceSubscriber<H: Sliced> {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [H::Item], H>,
    listener: Listener<ipc::Service>,
}

/// A received header with a copy of its slice.
pub type Received<H> = (H, Vec<<H as Sliced>::Item>);

/// The plan publisher (header + segments).
pub type PlanPublisher = SlicePublisher<PlanHeader>;
/// The plan subscriber.
pub type PlanSubscriber = SliceSubscriber<PlanHeader>;
/// The guard profile publisher (header + control values).
pub type GuardPublisher = SlicePublisher<GuardHeader>;
/// The guard profile subscriber.
pub type GuardSubscriber = SliceSubscriber<GuardHeader>;

impl Bus {
    /// Joins namespace `ns` as node `name`. The process handles SIGINT/SIGTERM through the bus
    /// (its `Waiter` reports them, `pause` returns false).
    pub fn new(ns: &str, name: &str) -> Result<Bus, BusError> {
        Bus::join(ns, name, SignalHandlingMode::HandleTerminationRequests)
    }

    /// Joins namespace `ns` as node `name` in a process that handles SIGINT/SIGTERM itself
    /// (the arena): the bus leaves the signals alone.
    pub fn with_own_signals(ns: &str, name: &str) -> Result<Bus, BusError> {
        Bus::join(ns, name, SignalHandlingMode::Disabled)
    }

    fn join(ns: &str, name: &str, signals: SignalHandlingMode) -> Result<Bus, BusError> {
        let cfg = config(ns)?;
        let node_name = tri!(NodeName::new(name), format!("node name {name:?}"));
        let node = tri!(
            NodeBuilder::new()
                .name(&node_name)
                .config(&cfg)
                .signal_handling_mode(signals)
                .create::<ipc::Service>(),
            format!("create node {name} in namespace {ns}")
        );
        // iceoryx2 installs its SIGINT/SIGTERM handler at the first wait; until then a signal
        // takes the default action and kills the process before its last word (a tracker's
        // stop), as a SIGTERM right after a ready line did. So install it now. Looking consumes
        // a request that came in meanwhile: raise it again for the process's own loop to see.
        if signals == SignalHandlingMode::HandleTerminationRequests
            && let Err(iceoryx2::node::NodeWaitFailure::TerminationRequest) =
                node.wait(std::time::Duration::ZERO)
        {
            // SAFETY: raising a signal whose handler is installed has no preconditions.
            unsafe {
                libc::raise(libc::SIGTERM);
            }
        }
        Ok(Bus {
            node,
            namespace: ns.to_string(),
        })
    }

    /// The node.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// Sleeps for `d`; false once SIGINT or SIGTERM arrived. A sleep cut short by another
    /// interruption (SIGSTOP and SIGCONT, a debugger) is not a reason to stop.
    pub fn pause(&self, d: std::time::Duration) -> bool {
        use iceoryx2::node::NodeWaitFailure;
        match self.node.wait(d) {
            Ok(()) => true,
            // A real SIGINT is still pending after the EINTR: this check sees it.
            Err(NodeWaitFailure::Interrupt) => self.node.wait(std::time::Duration::ZERO).is_ok(),
            Err(_) => false,
        }
    }

    /// The namespace.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    pub(crate) fn service_name(&self, topic: Topic) -> Result<ServiceName, BusError> {
        let name = topic.name(&self.namespace);
        Ok(tri!(
            ServiceName::new(&name),
            format!("service name {name}")
        ))
    }

    pub(crate) fn event(
        &self,
        topic: Topic,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, BusError> {
        let name = self.service_name(topic)?;
        let q = topic.qos();
        Ok(tri!(
            self.node
                .service_builder(&name)
                .event()
                // One event id: a listener's drain swaps one counter per possible id, and the
                // default (255) made it touch 2 KiB of shared memory on every wake-up.
                .event_id_max_value(DATA.as_value())
                // One notifier per publisher, one listener per subscriber: a notify visits every
                // listener slot.
                .max_notifiers(q.max_publishers)
                .max_listeners(q.max_subscribers)
                .max_nodes(64)
                .open_or_create(),
            format!("open event service {}", topic.name(&self.namespace))
        ))
    }

    /// The publish-subscribe service of `topic` with the pipeline's QoS, for raw ports (the
    /// benchmark's spin mode polls without the event service).
    pub fn pubsub<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        BusError,
    > {
        let name = self.service_name(topic)?;
        let q = topic.qos();
        Ok(tri!(
            self.node
                .service_builder(&name)
                .publish_subscribe::<T>()
                .history_size(q.history)
                .subscriber_max_buffer_size(q.buffer)
                .max_subscribers(q.max_subscribers)
                .max_publishers(q.max_publishers)
                .max_nodes(64)
                .enable_safe_overflow(true)
                .open_or_create(),
            format!("open service {}", topic.name(&self.namespace))
        ))
    }

    /// A publisher on `topic`.
    pub fn publisher<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
    ) -> Result<Publisher<T>, BusError> {
        let publisher = tri!(
            self.pubsub::<T>(topic)?.publisher_builder().create(),
            format!("publisher on {}", topic.name(&self.namespace))
        );
        let notifier = tri!(
            self.event(topic)?
                .notifier_builder()
                .default_event_id(DATA)
                .create(),
            "notifier"
        );
        Ok(Publisher {
            publisher,
            notifier,
        })
    }

    /// A subscriber on `topic`.
    pub fn subscriber<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
    ) -> Result<Subscriber<T>, BusError> {
        let subscriber = tri!(
            self.pubsub::<T>(topic)?.subscriber_builder().create(),
            format!("subscriber on {}", topic.name(&self.namespace))
        );
        let listener = tri!(self.event(topic)?.listener_builder().create(), "listener");
        Ok(Subscriber {
            subscriber,
            listener,
        })
    }

    /// The plan's publish-subscribe service, for raw ports.
    pub fn plan_service(
        &self,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<
            ipc::Service,
            [PlanSegment],
            PlanHeader,
        >,
        BusError,
    > {
        self.sliced_service::<PlanHeader>()
    }

    fn sliced_service<H: Sliced>(
        &self,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [H::Item], H>,
        BusError,
    > {
        let name = self.service_name(H::TOPIC)?;
        let q = H::TOPIC.qos();
        Ok(tri!(
            self.node
                .service_builder(&name)
                .publish_subscribe::<[H::Item]>()
                .user_header::<H>()
                .history_size(q.history)
                .subscriber_max_buffer_size(q.buffer)
                .subscriber_max_borrowed_samples(2)
                .max_subscribers(q.max_subscribers)
                .max_publishers(q.max_publishers)
                .max_nodes(64)
                .enable_safe_overflow(true)
                .open_or_create(),
            format!("open the {} service", H::TOPIC.name(&self.namespace))
        ))
    }

    fn slice_publisher<H: Sliced>(&self) -> Result<SlicePublisher<H>, BusError> {
        let publisher = tri!(
            self.sliced_service::<H>()?
                .publisher_builder()
                .max_loaned_samples(1)
                .initial_max_slice_len(H::MAX_LEN)
                .create(),
            format!("{} publisher", H::TOPIC.name(&self.namespace))
        );
        let notifier = tri!(
            self.event(H::TOPIC)?
                .notifier_builder()
                .default_event_id(DATA)
                .create(),
            format!("{} notifier", H::TOPIC.name(&self.namespace))
        );
        Ok(SlicePublisher {
            publisher,
            notifier,
        })
    }

    fn slice_subscriber<H: Sliced>(&self) -> Result<SliceSubscriber<H>, BusError> {
        let subscriber = tri!(
            self.sliced_service::<H>()?.subscriber_builder().create(),
            format!("{} subscriber", H::TOPIC.name(&self.namespace))
        );
        let listener = tri!(
            self.event(H::TOPIC)?.listener_builder().create(),
            format!("{} listener", H::TOPIC.name(&self.namespace))
        );
        Ok(SliceSubscriber {
            subscriber,
            listener,
        })
    }

    /// The plan publisher.
    pub fn plan_publisher(&self) -> Result<PlanPublisher, BusError> {
        self.slice_publisher()
    }

    /// A plan subscriber (receives the current plan at once, from history).
    pub fn plan_subscriber(&self) -> Result<PlanSubscriber, BusError> {
        self.slice_subscriber()
    }

    /// The guard profile publisher (open spacing).
    pub fn guard_publisher(&self) -> Result<GuardPublisher, BusError> {
        self.slice_publisher()
    }

    /// A guard profile subscriber (receives the current profile at once, from history).
    pub fn guard_subscriber(&self) -> Result<GuardSubscriber, BusError> {
        self.slice_subscriber()
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Publisher<T> {
    /// Sends a copy and wakes the subscribers; returns how many subscribers got it.
    pub fn send(&self, value: T) -> Result<usize, BusError> {
        let n = tri!(self.publisher.send_copy(value), "send");
        tri!(self.notifier.notify(), "notify");
        Ok(n)
    }

    /// Delivers history to subscribers that joined since the last send.
    pub fn update_connections(&self) -> Result<(), BusError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        tri!(self.publisher.update_connections(), "update connections");
        Ok(())
    }
}

pub(crate) fn drain(listener: &Listener<ipc::Service>) -> Result<(), BusError> {
    // Events coalesce: consume them all, then drain the data; otherwise the WaitSet spins.
    tri!(listener.try_wait(|_| {}), "drain listener");
    Ok(())
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Subscriber<T> {
    /// The listener to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Consumes pending events and samples; returns the newest sample, if any.
    pub fn latest(&self) -> Result<Option<T>, BusError> {
        drain(&self.listener)?;
        let mut last = None;
        while let Some(sample) = tri!(self.subscriber.receive(), "receive") {
            last = Some(*sample);
        }
        Ok(last)
    }

    /// Consumes pending events and returns every pending sample, oldest first.
    pub fn all(&self, out: &mut Vec<T>) -> Result<(), BusError> {
        drain(&self.listener)?;
        while let Some(sample) = tri!(self.subscriber.receive(), "receive") {
            out.push(*sample);
        }
        Ok(())
    }
}

impl<H: Sliced> SlicePublisher<H> {
    /// Publishes a header and its slice.
    pub fn send(&self, header: &H, items: &[H::Item]) -> Result<(), BusError> {
        self.send_built(items.len(), |i| items[i], || *header)
    }

    /// Publishes a sample of `len` elements built in place in shared memory (`item(i)` is the
    /// i-th; nothing is copied afterwards), with the header `header()` returns once they are
    /// written (its count set to `len`).
    pub fn send_built(
        &self,
        len: usize,
        item: impl FnMut(usize) -> H::Item,
        header: impl FnOnce() -> H,
    ) -> Result<(), BusError> {
        let topic = H::TOPIC.name("");
        if len > H::MAX_LEN {
            return Err(BusError {
                what: format!("publish {topic}"),
                detail: format!("{len} elements exceed the maximum of {}", H::MAX_LEN),
            });
        }
        let sample = tri!(
            self.publisher.loan_slice_uninit(len),
            format!("loan {topic} sample")
        );
        let mut sample = sample.write_from_fn(item);
        *sample.user_header_mut() = header().with_len(len);
        tri!(sample.send(), format!("send {topic}"));
        tri!(self.notifier.notify(), format!("notify {topic}"));
        Ok(())
    }

    /// Delivers the current sample (history) to subscribers that joined since the last send.
    pub fn update_connections(&self) -> Result<(), BusError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        tri!(
            self.publisher.update_connections(),
            format!("update {} connections", H::TOPIC.name(""))
        );
        Ok(())
    }
}

impl<H: Sliced> SliceSubscriber<H> {
    /// The listener to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// The newest sample received since the last call, if any.
    pub fn latest(&self) -> Result<Option<Received<H>>, BusError> {
        let mut items = Vec::new();
        Ok(self.latest_into(&mut items)?.map(|h| (h, items)))
    }

    /// Like `latest`, copying the slice into `items` (reused, so a steady stream does not
    /// allocate).
    pub fn latest_into(&self, items: &mut Vec<H::Item>) -> Result<Option<H>, BusError> {
        self.latest_with(|header, s| {
            items.clear();
            items.extend_from_slice(s);
            *header
        })
    }

    /// Calls `f` on the newest sample in place, in shared memory (zero copy), if one arrived
    /// since the last call; older ones are released unread.
    pub fn latest_with<R>(
        &self,
        f: impl FnOnce(&H, &[H::Item]) -> R,
    ) -> Result<Option<R>, BusError> {
        drain(&self.listener)?;
        let mut last = None;
        while let Some(sample) = tri!(
            self.subscriber.receive(),
            format!("receive {}", H::TOPIC.name(""))
        ) {
            last = Some(sample);
        }
        Ok(last.map(|s| f(s.user_header(), s.payload())))
    }
}

/// Names of the live nodes of namespace `ns`.
pub fn live_nodes(ns: &str) -> Result<Vec<String>, BusError> {
    let cfg = config(ns)?;
    let mut names = Vec::new();
    tri!(
        Node::<ipc::Service>::list(&cfg, |state| {
            if let NodeState::Alive(view) = state {
                names.push(
                    view.details()
                        .as_ref()
                        .map(|d| d.name().to_string())
                        .unwrap_or_default(),
                );
            }
            CallbackProgression::Continue
        }),
        "list nodes"
    );
    Ok(names)
}

/// Removes every file of namespace `ns` — its root directory and the shared-memory objects with
/// its prefix — once no process uses it (after a run, or what a crashed one left). Deleting the
/// files is complete where iceoryx2's dead-node cleanup is not: in 0.10 that waits forever on a
/// connection whose process was killed while setting it up.
pub fn remove_namespace(ns: &str) -> Result<(), BusError> {
    check_namespace(ns)?;
    let _ = std::fs::remove_dir_all(root_dir(ns));
    let prefix = prefix(ns);
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(())
}

/// Files of namespace `ns` still present (root directory entries and shared memory).
pub fn namespace_files(ns: &str) -> Vec<String> {
    let mut out = Vec::new();
    let prefix = prefix(ns);
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        out.extend(
            entries
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix)),
        );
    }
    if std::path::Path::new(&root_dir(ns)).exists() {
        out.push(root_dir(ns));
    }
    out
}
