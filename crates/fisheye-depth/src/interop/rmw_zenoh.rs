//! ROS 2 over Zenoh as rmw_zenoh (ROS 2 Jazzy and later) lays it out, so that a ROS 2 graph on
//! another host receives `gateway`'s streams as topics (rmw_zenoh's docs/design.md): the data key
//! of a topic, the liveliness tokens of the node and its publishers (what `ros2 topic list` and
//! `ros2 node list` read), and the attachment every sample carries. Strings and bytes only; the
//! Zenoh session is the CLI's.

/// A ROS 2 message type: its DDS name (the key's type part) and its RIHS01 type hash (Jazzy's
/// type descriptions; sha256 of the canonical type description, REP 2011).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RosType {
    /// `sensor_msgs/msg/Image`.
    pub name: &'static str,
    /// `RIHS01_` and 64 hex digits.
    pub hash: &'static str,
}

pub const IMAGE: RosType = RosType {
    name: "sensor_msgs/msg/Image",
    hash: "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
};
pub const COMPRESSED_IMAGE: RosType = RosType {
    name: "sensor_msgs/msg/CompressedImage",
    hash: "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
};
pub const POINT_CLOUD2: RosType = RosType {
    name: "sensor_msgs/msg/PointCloud2",
    hash: "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
};
pub const CAMERA_INFO: RosType = RosType {
    name: "sensor_msgs/msg/CameraInfo",
    hash: "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
};
pub const TF_MESSAGE: RosType = RosType {
    name: "tf2_msgs/msg/TFMessage",
    hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
};

impl RosType {
    /// The DDS-style name rmw_zenoh puts in keys: `sensor_msgs::msg::dds_::Image_`.
    pub fn dds_name(&self) -> String {
        let mut parts = self.name.split('/');
        let (package, kind, message) = (
            parts.next().unwrap_or_default(),
            parts.next().unwrap_or_default(),
            parts.next().unwrap_or_default(),
        );
        format!("{package}::{kind}::dds_::{message}_")
    }
}

/// The QoS of a publisher as rmw_zenoh writes it in its token: fields equal to rmw_zenoh's
/// defaults (reliable, volatile, keep-last 42, no deadline, lifespan or lease, automatic
/// liveliness) left empty. The gateway's topics are best-effort, keep-last `depth`
/// (sensor data): `2::,5:,:,:,,` for a depth of 5.
pub fn best_effort_qos(depth: u32) -> String {
    format!("2::,{depth}:,:,:,,")
}

/// `/` -> `%`, as rmw_zenoh mangles names inside a token.
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The data key of `topic` (`/cam0/depth`) of `ros_type` in `domain`:
/// `0/cam0/depth/sensor_msgs::msg::dds_::Image_/RIHS01_...` (one leading and one trailing `/`
/// of the topic dropped, the inner ones kept).
pub fn data_key(domain: u32, topic: &str, ros_type: &RosType) -> String {
    let topic = topic.strip_prefix('/').unwrap_or(topic);
    let topic = topic.strip_suffix('/').unwrap_or(topic);
    format!("{domain}/{topic}/{}/{}", ros_type.dds_name(), ros_type.hash)
}

/// A node in the ROS graph, as the tokens name it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RosNode {
    pub domain: u32,
    /// The Zenoh session's id (`session.zid().to_string()`).
    pub zid: String,
    /// The node's id within the session (decimal).
    pub node_id: u32,
    /// `/` for the root namespace.
    pub namespace: String,
    pub name: String,
}

impl RosNode {
    /// The enclave part: `%` (none set).
    const ENCLAVE: &'static str = "%";

    /// `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<name>`.
    pub fn token(&self) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{}/NN/{}/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            self.node_id,
            Self::ENCLAVE,
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The token of publisher `entity_id` of this node on `topic`:
    /// `@ros2_lv/<domain>/<zid>/<nid>/<eid>/MP/<enclave>/<namespace>/<name>/<topic>/<type>/<hash>/<qos>`.
    pub fn publisher_token(
        &self,
        entity_id: u32,
        topic: &str,
        ros_type: &RosType,
        qos: &str,
    ) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{entity_id}/MP/{}/{}/{}/{}/{}/{}/{qos}",
            self.domain,
            self.zid,
            self.node_id,
            Self::ENCLAVE,
            mangle(&self.namespace),
            mangle(&self.name),
            mangle(topic),
            mangle(&ros_type.dds_name()),
            mangle(ros_type.hash),
        )
    }
}

/// The attachment of every sample (rmw_zenoh 0.2.4 and later, Jazzy): the publication's
/// sequence number and source time (ns since the Unix epoch), both little-endian i64, then the
/// publisher's GID as a length-prefixed 16 bytes (Zenoh's serialization of a `[u8; 16]`). A
/// sample without it is dropped by rmw_zenoh's subscribers.
pub fn attachment(sequence: i64, timestamp_ns: i64, gid: &[u8; 16]) -> [u8; 33] {
    let mut out = [0u8; 33];
    out[..8].copy_from_slice(&sequence.to_le_bytes());
    out[8..16].copy_from_slice(&timestamp_ns.to_le_bytes());
    out[16] = 16;
    out[17..].copy_from_slice(gid);
    out
}

/// A 16-byte GID for a publisher from its token (FNV-1a over the text, twice with different
/// offsets: stable and distinct per publisher; subscribers only pass it on as the message's
/// publisher GID).
pub fn gid_of(token: &str) -> [u8; 16] {
    let hash = |offset: u64| {
        token.bytes().fold(offset, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        })
    };
    let mut gid = [0u8; 16];
    gid[..8].copy_from_slice(&hash(0xcbf2_9ce4_8422_2325).to_le_bytes());
    gid[8..].copy_from_slice(&hash(0x6c62_272e_07bb_0142).to_le_bytes());
    gid
}

#[cfg(test)]
mod tests {
    use super::*;

    const STRING: RosType = RosType {
        name: "std_msgs/msg/String",
        hash: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    };

    /// The examples of rmw_zenoh's docs/design.md.
    #[test]
    fn keys_and_tokens_match_the_design_documents_examples() {
        assert_eq!(
            data_key(0, "/chatter", &STRING),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert_eq!(
            data_key(0, "/robot1/chatter", &STRING),
            "0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        let listener = RosNode {
            domain: 2,
            zid: "aac3178e146ba6f1fc6e6a4085e77f21".to_owned(),
            node_id: 0,
            namespace: "/".to_owned(),
            name: "listener".to_owned(),
        };
        assert_eq!(
            listener.token(),
            "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
        );
        let talker = RosNode {
            zid: "8b20917502ee955ac4476e0266340d5c".to_owned(),
            name: "talker".to_owned(),
            ..listener
        };
        assert_eq!(
            talker.publisher_token(10, "/chatter", &STRING, "::,7:,:,:,,"),
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
        );
        assert_eq!(best_effort_qos(5), "2::,5:,:,:,,");
        assert_eq!(IMAGE.dds_name(), "sensor_msgs::msg::dds_::Image_");
        assert_eq!(TF_MESSAGE.dds_name(), "tf2_msgs::msg::dds_::TFMessage_");
    }

    #[test]
    fn the_attachment_is_sequence_time_and_gid() {
        let gid = gid_of("@ros2_lv/0/x/0/1/MP");
        let bytes = attachment(1, 1_700_000_000_000_000_000, &gid);
        assert_eq!(bytes[..8], 1i64.to_le_bytes());
        assert_eq!(bytes[8..16], 1_700_000_000_000_000_000i64.to_le_bytes());
        assert_eq!(bytes[16], 16);
        assert_eq!(bytes[17..], gid);
        assert_ne!(gid_of("a"), gid_of("b"));
    }
}
