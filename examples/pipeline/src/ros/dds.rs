//! The live node over DDS (feature `ros2-node`): [`Node`] subscribes to the cloud, `/tf`,
//! `/tf_static` and the collision topic as a ROS 2 node does (DDS topic `rt/<name>`, type
//! `pkg::msg::dds_::Type_`, CDR payloads), runs [`NodeCore`] over an [`OnlineSession`] and
//! publishes the costmap, the TE cloud and the status at [`NodeConfig::publish_rate_hz`];
//! pure Rust ([`rustdds`], RTPS over UDP), no ROS install. docs/reference/node.md.
//!
//! # Discovery
//! Participants find each other by SPDP multicast and, on one host, also by unicast to the
//! well-known ports on `127.0.0.1` (rustdds' same-host loopback), so a node and its peers on
//! one machine meet without multicast on the loopback interface.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use rustdds::no_key::SerializerAdapter;
use rustdds::no_key::{DataReader, DataWriter, Decode, DefaultDecoder, DeserializerAdapter};
use rustdds::policy;
use rustdds::{
    DomainParticipant, DomainParticipantBuilder, QosPolicies, QosPolicyBuilder,
    RepresentationIdentifier, Topic, TopicDescription, TopicKind,
};

pub use rustdds;

use super::msgs::{dds_type_name, definitions};
use super::node::{Durability, Input, NodeConfig, NodeCore, Outputs, QosConfig, Reliability};
use crate::session::OnlineSession;

/// One serialised message as ROS 2 puts it on the wire: the 4-byte CDR encapsulation header,
/// then the body (what [`super::cdr::CdrReader`] reads and [`super::cdr::CdrWriter`] writes).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CdrMessage(pub Vec<u8>);

/// A payload that does not fit the adapter.
#[derive(Debug, thiserror::Error)]
#[error("DDS payload: {0}")]
pub struct PayloadError(String);

/// The (de)serialiser of [`CdrMessage`]: the payload passes as it is; the encapsulation
/// header travels as the RTPS representation identifier.
pub struct CdrAdapter;

impl SerializerAdapter<CdrMessage> for CdrAdapter {
    type Error = PayloadError;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    fn to_bytes(value: &CdrMessage) -> std::result::Result<rustdds::bytes::Bytes, PayloadError> {
        match value.0.split_first_chunk::<4>() {
            Some(([0, 1, _, _], body)) => Ok(rustdds::bytes::Bytes::copy_from_slice(body)),
            _ => Err(PayloadError(
                "only little-endian plain CDR (header 00 01) is published".into(),
            )),
        }
    }
}

const ENCODINGS: [RepresentationIdentifier; 2] = [
    RepresentationIdentifier::CDR_LE,
    RepresentationIdentifier::CDR_BE,
];

impl DeserializerAdapter<CdrMessage> for CdrAdapter {
    type Error = PayloadError;
    type Decoded = CdrMessage;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &ENCODINGS
    }

    fn transform_decoded(decoded: CdrMessage) -> CdrMessage {
        decoded
    }
}

/// The decoder of [`CdrAdapter`].
#[derive(Clone, Copy, Debug)]
pub struct CdrDecoder;

impl Decode<'_, CdrMessage> for CdrDecoder {
    type Error = PayloadError;

    fn decode_bytes(
        self,
        input_bytes: &[u8],
        encoding: RepresentationIdentifier,
    ) -> std::result::Result<CdrMessage, PayloadError> {
        if !ENCODINGS.contains(&encoding) {
            return Err(PayloadError(format!(
                "encoding {:?} is not plain CDR",
                encoding.to_bytes()
            )));
        }
        let mut v = Vec::with_capacity(input_bytes.len() + 4);
        v.extend_from_slice(&encoding.to_bytes());
        v.extend_from_slice(&[0, 0]);
        v.extend_from_slice(input_bytes);
        Ok(CdrMessage(v))
    }
}

impl DefaultDecoder<CdrMessage> for CdrAdapter {
    type Decoder = CdrDecoder;
    const DECODER: CdrDecoder = CdrDecoder;
}

/// A writer of serialised messages.
pub type Writer = DataWriter<CdrMessage, CdrAdapter>;
/// A reader of serialised messages.
pub type Reader = DataReader<CdrMessage, CdrAdapter>;

/// The DDS QoS of `q` (a reliable writer blocks at most 100 ms on a full reader).
pub fn qos_policies(q: &QosConfig) -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(match q.reliability {
            Reliability::Reliable => policy::Reliability::Reliable {
                max_blocking_time: rustdds::Duration::from_millis(100),
            },
            Reliability::BestEffort => policy::Reliability::BestEffort,
        })
        .durability(match q.durability {
            Durability::Volatile => policy::Durability::Volatile,
            Durability::TransientLocal => policy::Durability::TransientLocal,
        })
        .history(policy::History::KeepLast {
            depth: i32::try_from(q.depth).unwrap_or(i32::MAX),
        })
        .build()
}

/// A DDS participant in `domain_id`.
///
/// # Errors
/// The sockets cannot be opened (the domain's ports are taken, no network).
pub fn participant(domain_id: u16) -> Result<DomainParticipant> {
    DomainParticipantBuilder::new(domain_id)
        .build()
        .map_err(|e| anyhow!("DDS participant in domain {domain_id}: {e:?}"))
}

/// A writer of the ROS 2 topic `dds_topic` (`rt/…`) of type `ros_type` (`pkg/msg/Type`).
///
/// # Errors
/// DDS refuses the topic or the writer.
pub fn writer(
    participant: &DomainParticipant,
    dds_topic: &str,
    ros_type: &str,
    qos: &QosConfig,
) -> Result<Writer> {
    let q = qos_policies(qos);
    let topic = topic(participant, dds_topic, ros_type, &q)?;
    let publisher = participant
        .create_publisher(&q)
        .map_err(|e| anyhow!("publisher of {dds_topic}: {e:?}"))?;
    publisher
        .create_datawriter_no_key::<CdrMessage, CdrAdapter>(&topic, Some(q))
        .map_err(|e| anyhow!("writer of {dds_topic}: {e:?}"))
}

/// The DDS topic `dds_topic` (`rt/…`) of the ROS 2 type `ros_type` (`pkg/msg/Type`), keyless.
fn topic(
    participant: &DomainParticipant,
    dds_topic: &str,
    ros_type: &str,
    q: &QosPolicies,
) -> Result<Topic> {
    participant
        .create_topic(
            dds_topic.to_string(),
            dds_type_name(ros_type),
            q,
            TopicKind::NoKey,
        )
        .map_err(|e| anyhow!("topic {dds_topic}: {e:?}"))
}

/// A reader of the ROS 2 topic `dds_topic` (`rt/…`) of type `ros_type` (`pkg/msg/Type`).
///
/// # Errors
/// DDS refuses the topic or the reader.
pub fn reader(
    participant: &DomainParticipant,
    dds_topic: &str,
    ros_type: &str,
    qos: &QosConfig,
) -> Result<Reader> {
    let q = qos_policies(qos);
    let topic = topic(participant, dds_topic, ros_type, &q)?;
    let subscriber = participant
        .create_subscriber(&q)
        .map_err(|e| anyhow!("subscriber of {dds_topic}: {e:?}"))?;
    subscriber
        .create_datareader_no_key::<CdrMessage, CdrAdapter>(&topic, Some(q))
        .map_err(|e| anyhow!("reader of {dds_topic}: {e:?}"))
}

/// Writes one message.
///
/// # Errors
/// DDS refuses it (e.g. a reliable reader did not make room within the blocking time).
pub fn publish(writer: &Writer, bytes: Vec<u8>) -> Result<()> {
    writer
        .write(CdrMessage(bytes), None)
        .map_err(|e| anyhow!("write to {}: {e:?}", writer.topic().name()))
}

/// Samples a reader takes per input and loop turn, so that one busy topic cannot starve the
/// others.
const TAKE_PER_TURN: usize = 64;

/// The live node: see the [module docs](self).
pub struct Node {
    core: NodeCore,
    inputs: Vec<(Input, Reader)>,
    costmap: Writer,
    te_cloud: Option<Writer>,
    status: Option<Writer>,
    // Dropped last: the readers and writers belong to it.
    _participant: DomainParticipant,
}

impl Node {
    /// Joins DDS domain `config.domain_id` and creates the node's readers and writers.
    ///
    /// # Errors
    /// An invalid config (naming the key), or DDS refusing a participant, topic, reader or
    /// writer.
    pub fn new(config: NodeConfig) -> Result<Self> {
        config.validate().map_err(|e| anyhow!(e))?;
        let participant = participant(config.domain_id)?;
        let (cloud_type, _) = definitions::point_cloud2();
        let (tf_type, _) = definitions::tf_message();
        let (bool_type, _) = definitions::bool();
        let mut inputs = vec![
            (
                Input::Tf,
                reader(
                    &participant,
                    &config.dds_topic(&config.tf_topic),
                    tf_type,
                    &config.qos.tf,
                )?,
            ),
            (
                Input::TfStatic,
                reader(
                    &participant,
                    &config.dds_topic(&config.tf_static_topic),
                    tf_type,
                    &config.qos.tf_static,
                )?,
            ),
        ];
        if !config.collision_topic.is_empty() {
            inputs.push((
                Input::Collision,
                reader(
                    &participant,
                    &config.dds_topic(&config.collision_topic),
                    bool_type,
                    &config.qos.collision,
                )?,
            ));
        }
        inputs.push((
            Input::Points,
            reader(
                &participant,
                &config.dds_topic(&config.points_topic),
                cloud_type,
                &config.qos.points,
            )?,
        ));
        let costmap = writer(
            &participant,
            &config.dds_topic(&config.costmap_topic),
            definitions::occupancy_grid().0,
            &config.qos.costmap,
        )?;
        let te_cloud = (!config.te_cloud_topic.is_empty())
            .then(|| {
                writer(
                    &participant,
                    &config.dds_topic(&config.te_cloud_topic),
                    cloud_type,
                    &config.qos.te_cloud,
                )
            })
            .transpose()?;
        let status = (!config.status_topic.is_empty())
            .then(|| {
                writer(
                    &participant,
                    &config.dds_topic(&config.status_topic),
                    definitions::string().0,
                    &config.qos.status,
                )
            })
            .transpose()?;
        Ok(Self {
            core: NodeCore::new(config),
            inputs,
            costmap,
            te_cloud,
            status,
            _participant: participant,
        })
    }

    /// The node's logic (counters, tf tree).
    pub fn core(&self) -> &NodeCore {
        &self.core
    }

    /// Takes what arrived on every input (at most a bounded number per topic), pushes it
    /// into `session`; returns whether anything arrived.
    ///
    /// # Errors
    /// An error of the session.
    pub fn step(&mut self, session: &mut OnlineSession) -> Result<bool> {
        let mut busy = false;
        for (input, reader) in &mut self.inputs {
            for _ in 0..TAKE_PER_TURN {
                match reader.take_next_sample() {
                    Ok(Some(sample)) => {
                        busy = true;
                        let now = Instant::now();
                        self.core.handle(session, *input, &sample.value().0, now)?;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        busy = true;
                        self.core.count_malformed(*input, &format!("{e:?}"));
                    }
                }
            }
        }
        self.core.flush(session, Instant::now(), false)?;
        session.poll()?;
        Ok(busy)
    }

    /// Publishes the costmap (when there is one), the TE cloud and the status now.
    ///
    /// # Errors
    /// A failed prediction, costmap build or write.
    pub fn publish(&mut self, session: &mut OnlineSession) -> Result<Outputs> {
        let out = self.core.outputs(session)?;
        if let Some(grid) = &out.costmap {
            publish(&self.costmap, grid.clone())?;
        }
        if let (Some(w), Some(cloud)) = (&self.te_cloud, &out.te_cloud) {
            publish(w, cloud.clone())?;
        }
        if let Some(w) = &self.status {
            publish(w, out.status.clone())?;
        }
        Ok(out)
    }

    /// Runs until `stop` is set: takes the inputs, publishes every
    /// [`NodeConfig::publish_rate_hz`] period; the step in flight when `stop` is set is
    /// completed.
    ///
    /// # Errors
    /// An error of the session or a failed publication.
    pub fn run(&mut self, session: &mut OnlineSession, stop: &AtomicBool) -> Result<()> {
        let period = self.core.config().publish_period();
        let mut next = Instant::now() + period;
        while !stop.load(Ordering::SeqCst) {
            let busy = self.step(session)?;
            let now = Instant::now();
            if now >= next {
                self.publish(session)?;
                next = (next + period).max(now);
            } else if !busy {
                std::thread::sleep(Duration::from_millis(2).min(next - now));
            }
        }
        Ok(())
    }

    /// Ends the input: pushes every waiting cloud, finishes the session
    /// ([`OnlineSession::finish`]: the last graph cycle closes and is saved with a
    /// checkpoint directory) and publishes the final costmap, TE cloud and status (the
    /// costmap stays available to late subscribers while the node lives).
    ///
    /// # Errors
    /// An error of the session or a failed publication.
    pub fn finish(&mut self, session: &mut OnlineSession) -> Result<Outputs> {
        self.core.flush(session, Instant::now(), true)?;
        session.finish().context("finishing the session")?;
        self.publish(session)
    }
}
