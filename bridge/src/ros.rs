//! ROS 2 on ros2-client, as `run`, `replay` and `hil` use it: the DDS environment, context
//! and runtime; publishers and subscriptions of any channel of the table, built from its row
//! (topic, type, QoS) and carrying [`AnyMessage`]s, so callers loop over the table instead of
//! naming types.

use std::fmt::Debug;
use std::net::{IpAddr, Ipv4Addr};

use futures::future::BoxFuture;
use futures::stream::LocalBoxStream;
use futures::StreamExt;
use msgs::any::TypeVisitor;
use msgs::channels::{self, Channel, ChannelId, Durability, Qos, Reliability};
use msgs::{AnyMessage, RosMessage};
use ros2_client::qos::{History, QosProfile, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, Node, Publisher, Subscription};
use rustdds::DomainParticipantBuilder;

use crate::BridgeError;

/// A ROS 2 call that failed: what was being done, and ros2-client's error.
pub(crate) fn ros_err(what: &str, e: impl Debug) -> BridgeError {
    BridgeError::Ros {
        what: what.to_string(),
        reason: format!("{e:?}"),
    }
}

/// Where DDS may talk, from `ROS_AUTOMATIC_DISCOVERY_RANGE`. Unset means loopback only, so
/// that a node started by hand on a shared machine keeps its traffic on the host.
pub fn discovery_networks(range: Option<&str>) -> Result<Option<Vec<IpAddr>>, BridgeError> {
    match range.unwrap_or("") {
        "" | "LOCALHOST" => Ok(Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)])),
        "SUBNET" | "SYSTEM_DEFAULT" => Ok(None),
        other => Err(BridgeError::Usage(format!(
            "ROS_AUTOMATIC_DISCOVERY_RANGE={other}: this node supports LOCALHOST (its default), SUBNET and SYSTEM_DEFAULT"
        ))),
    }
}

/// `ROS_DOMAIN_ID` (ros2-client's `Context::new` does not read it); unset means 0.
pub fn domain_id(value: Option<&str>) -> Result<u16, BridgeError> {
    match value.map(str::trim).unwrap_or("") {
        "" => Ok(0),
        v => v.parse::<u16>().ok().filter(|d| *d <= 232).ok_or_else(|| {
            BridgeError::Usage(format!("ROS_DOMAIN_ID={v}: must be an integer in [0, 232]"))
        }),
    }
}

/// Checks a namespace against the ROS 2 naming rules before any DDS starts: absolute (`/`
/// first), tokens of letters, digits and underscores separated by single slashes, no token
/// starting with a digit, no `__`, no trailing slash.
pub fn check_namespace(namespace: &str) -> Result<(), BridgeError> {
    let bad = |why: &str| {
        Err(BridgeError::Usage(format!(
            "--namespace {namespace:?}: {why} (ROS 2 names: /token/token, each token letters, \
             digits and underscores, not starting with a digit)"
        )))
    };
    let Some(rest) = namespace.strip_prefix('/') else {
        return bad("must start with /");
    };
    if rest.is_empty() {
        return Ok(());
    }
    for token in rest.split('/') {
        if token.is_empty() {
            return bad("has an empty token (`//` or a trailing /)");
        }
        if let Some(c) = token
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return bad(&format!("has the character {c:?}"));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return bad(&format!("token {token:?} starts with a digit"));
        }
        if token.contains("__") {
            return bad(&format!("token {token:?} has a repeated underscore"));
        }
    }
    Ok(())
}

/// The DDS domain and discovery networks from the environment, as `run`, `replay` and `hil`
/// all read them.
pub fn environment() -> Result<(u16, Option<Vec<IpAddr>>), BridgeError> {
    let var = |name| std::env::var(name).ok();
    Ok((
        domain_id(var("ROS_DOMAIN_ID").as_deref())?,
        discovery_networks(var("ROS_AUTOMATIC_DISCOVERY_RANGE").as_deref())?,
    ))
}

/// The tokio runtime of a ROS 2 command: two workers are plenty for the DDS side.
pub fn runtime() -> Result<tokio::runtime::Runtime, BridgeError> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| BridgeError::Thread {
            what: "tokio runtime",
            source: e,
        })
}

pub fn context(domain: u16, networks: Option<Vec<IpAddr>>) -> Result<Context, BridgeError> {
    let mut builder = DomainParticipantBuilder::new(domain);
    if let Some(n) = networks {
        builder = builder.with_only_networks(n);
    }
    let participant = builder.build().map_err(|e| ros_err("DDS participant", e))?;
    Context::from_domain_participant(participant).map_err(|e| ros_err("ROS 2 context", e))
}

pub fn qos_profile(q: &Qos) -> QosProfile {
    let base = QosProfile::publisher_default().history(History::KeepLast { depth: q.depth });
    let base = match q.reliability {
        // Fail instead of waiting: a slow subscriber must never stall the publish path.
        Reliability::Reliable => base.reliability_reliable(WhenFull::Fail),
        Reliability::BestEffort => base.reliability_best_effort(),
    };
    base.durability(match q.durability {
        Durability::Volatile => ros2_client::qos::Durability::Volatile,
        Durability::TransientLocal => ros2_client::qos::Durability::TransientLocal,
    })
}

/// The QoS of services: the ROS 2 default (reliable, volatile, keep last 10).
pub fn service_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Fail)
        .history(History::KeepLast { depth: 10 })
}

pub fn type_name(full: &str) -> Result<MessageTypeName, BridgeError> {
    match full.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => Ok(MessageTypeName::new(pkg, ty)),
        _ => Err(msgs::MsgsError::BadTypeName(full.to_string()).into()),
    }
}

/// A topic by absolute name, type and QoS.
pub fn topic(
    node: &Node,
    name: &Name,
    type_name_full: &str,
    qos: &Qos,
) -> Result<(rustdds::Topic, QosProfile), BridgeError> {
    let profile = qos_profile(qos);
    let t = node
        .create_topic(name, type_name(type_name_full)?, &profile)
        .map_err(|e| ros_err(&name.to_string(), e))?;
    Ok((t, profile))
}

/// A topic name resolved under `namespace`.
pub fn topic_name(c: &Channel, namespace: &str) -> Result<Name, BridgeError> {
    Name::parse(&c.resolve(namespace)).map_err(|e| ros_err(c.topic, e))
}

/// A publisher of any type of the table on `name`.
pub fn publisher_on(
    node: &mut Node,
    name: &Name,
    type_name_full: &str,
    qos: &Qos,
) -> Result<Publisher<AnyMessage>, BridgeError> {
    let (t, profile) = topic(node, name, type_name_full, qos)?;
    node.create_publisher(&t, Some(profile))
        .map_err(|e| ros_err("publisher", e))
}

/// The publisher of channel `id` under `namespace`, as its table row says.
pub fn publisher(
    node: &mut Node,
    namespace: &str,
    id: ChannelId,
) -> Result<Publisher<AnyMessage>, BridgeError> {
    let c = channels::channel(id);
    publisher_on(node, &topic_name(c, namespace)?, c.type_name, &c.qos)
}

/// Publishes `m` on `p`; a message of another type than the channel's is a bug in the
/// caller, refused here rather than sent with the wrong bytes.
pub fn publish(p: &Publisher<AnyMessage>, id: ChannelId, m: AnyMessage) -> bool {
    debug_assert_eq!(m.type_name(), channels::channel(id).type_name);
    p.publish(m).is_ok()
}

/// A subscription to a channel, whatever its type: its messages as [`AnyMessage`]s.
pub trait AnySubscription {
    /// The messages as they arrive; a message that cannot be read is an error in the stream.
    fn messages(&self) -> LocalBoxStream<'_, Result<AnyMessage, String>>;
    /// Waits until a publisher matches.
    fn wait_for_publisher<'a>(&'a self, node: &'a Node) -> BoxFuture<'a, ()>;
}

impl<M: RosMessage + Into<AnyMessage>> AnySubscription for Subscription<M> {
    fn messages(&self) -> LocalBoxStream<'_, Result<AnyMessage, String>> {
        self.async_stream()
            .map(|r| r.map(|(m, _)| m.into()).map_err(|e| format!("{e:?}")))
            .boxed_local()
    }

    fn wait_for_publisher<'a>(&'a self, node: &'a Node) -> BoxFuture<'a, ()> {
        Box::pin(Subscription::wait_for_publisher(self, node))
    }
}

/// Creates the typed reader of the channel's type.
struct Subscribe<'a> {
    node: &'a mut Node,
    topic: rustdds::Topic,
    qos: QosProfile,
}

impl TypeVisitor for Subscribe<'_> {
    type Output = Result<Box<dyn AnySubscription>, BridgeError>;

    fn visit<M: RosMessage + Into<AnyMessage>>(self) -> Self::Output {
        let s: Subscription<M> = self
            .node
            .create_subscription(&self.topic, Some(self.qos))
            .map_err(|e| ros_err("subscription", e))?;
        Ok(Box::new(s))
    }
}

/// The subscription to channel `id` under `namespace`, as its table row says.
pub fn subscription(
    node: &mut Node,
    namespace: &str,
    id: ChannelId,
) -> Result<Box<dyn AnySubscription>, BridgeError> {
    let c = channels::channel(id);
    let (topic, qos) = topic(node, &topic_name(c, namespace)?, c.type_name, &c.qos)?;
    AnyMessage::visit_type(c.type_name, Subscribe { node, topic, qos })
        .unwrap_or_else(|| Err(msgs::MsgsError::UnknownType(c.type_name.to_string()).into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scope_is_loopback() {
        assert_eq!(
            discovery_networks(None).unwrap(),
            Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)])
        );
        assert_eq!(
            discovery_networks(Some("LOCALHOST")).unwrap(),
            Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)])
        );
        assert_eq!(discovery_networks(Some("SUBNET")).unwrap(), None);
        assert!(discovery_networks(Some("OFF")).is_err());
    }

    #[test]
    fn domain_id_is_read() {
        assert_eq!(domain_id(None).unwrap(), 0);
        assert_eq!(domain_id(Some("42")).unwrap(), 42);
        assert!(domain_id(Some("233")).is_err());
        assert!(domain_id(Some("x")).is_err());
    }
}

#[cfg(test)]
mod namespace_tests {
    use super::check_namespace;

    #[test]
    fn namespaces_follow_the_ros2_naming_rules() {
        for good in ["/", "/sheartwin", "/rig_2/twin", "/_x"] {
            assert!(check_namespace(good).is_ok(), "{good}");
        }
        for (bad, why) in [
            ("bad", "must start with /"),
            ("/1abc", "starts with a digit"),
            ("/a//b", "empty token"),
            ("/a/", "empty token"),
            ("/a?b", "the character '?'"),
            ("/a b", "the character ' '"),
            ("/a__b", "repeated underscore"),
        ] {
            let e = check_namespace(bad).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }
}
