//! ROS 2 names and their rmw_zenoh key expressions (docs/ros2.md "Wire format").
//!
//! * topic data: `<domain_id>/<topic without leading slash>/<dds type>/<RIHS01 hash>`
//! * node liveliness token:
//!   `@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<node>`
//! * publisher liveliness token:
//!   `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/MP/<enclave>/<namespace>/<node>/<topic>/<dds type>/<hash>/<qos>`
//!
//! where names are "mangled" (`/` → `%`; the root namespace and the default
//! enclave `/` become `%`).
use crate::{Result, Ros2Error};

/// Highest ROS_DOMAIN_ID ROS 2 accepts (docs.ros.org "The ROS_DOMAIN_ID").
pub const MAX_DOMAIN_ID: u32 = 232;

/// Checks a domain id (0..=232).
pub fn validate_domain_id(id: u32) -> Result<()> {
    if id > MAX_DOMAIN_ID {
        return Err(Ros2Error::Config {
            field: "domain_id",
            msg: format!("{id}: expected 0..={MAX_DOMAIN_ID} (the ROS_DOMAIN_ID range)"),
        });
    }
    Ok(())
}

/// Checks one token of a ROS name: `[A-Za-z_][A-Za-z0-9_]*`.
pub fn validate_token(field: &'static str, token: &str) -> Result<()> {
    let err = |msg: String| Err(Ros2Error::Config { field, msg });
    let Some(first) = token.chars().next() else {
        return err("empty name (or an empty part between '/')".into());
    };
    if first.is_ascii_digit() {
        return err(format!(
            "{token:?}: a ROS name part must not start with a digit"
        ));
    }
    if let Some(c) = token
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
    {
        return err(format!(
            "{token:?}: character {c:?} is not allowed in a ROS name (use a-z, A-Z, 0-9, '_')"
        ));
    }
    Ok(())
}

/// Checks a topic prefix such as `hipponav` or `/lab/hipponav` and returns it
/// normalised without leading or trailing slash.
pub fn normalize_prefix(prefix: &str) -> Result<String> {
    let p = prefix.trim().trim_matches('/');
    if p.is_empty() {
        return Err(Ros2Error::Config {
            field: "prefix",
            msg: format!("{prefix:?}: expected a name such as \"hipponav\""),
        });
    }
    for t in p.split('/') {
        validate_token("prefix", t)?;
    }
    Ok(p.to_string())
}

/// Replaces every `/` by `%` (rmw_zenoh's mangling, so names fit in one chunk).
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// The fully qualified topic `/<prefix>/<robot>/<leaf>`.
pub fn robot_topic(prefix: &str, robot: &str, leaf: &str) -> String {
    format!("/{prefix}/{robot}/{leaf}")
}

/// The data key expression of a topic: `<domain>/<topic>/<dds type>/<hash>`.
pub fn topic_keyexpr(domain: u32, topic: &str, dds_type: &str, hash: &str) -> String {
    format!("{domain}/{}/{dds_type}/{hash}", topic.trim_matches('/'))
}

/// Durability of a publisher.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Durability {
    Volatile,
    /// Late joiners get the last `depth` samples.
    TransientLocal,
}

/// The QoS hipponav's publishers use: RELIABLE, KEEP_LAST `depth`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    pub durability: Durability,
    pub depth: usize,
}

impl Qos {
    /// rmw_zenoh's compact QoS key expression
    /// `<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>`
    /// where a field equal to the default profile (RELIABLE, VOLATILE,
    /// KEEP_LAST, infinite deadline/lifespan, AUTOMATIC liveliness) is empty.
    /// The rmw enum values: durability TRANSIENT_LOCAL = 1. The depth is always
    /// written (the defaults ROS publishers show, e.g. `::,10:,:,:,,`, carry it).
    pub fn keyexpr(&self) -> String {
        let durability = match self.durability {
            Durability::Volatile => "",
            Durability::TransientLocal => "1",
        };
        format!(":{durability}:,{}:,:,:,,", self.depth)
    }
}

/// A ROS 2 node: where its liveliness tokens live.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeName {
    pub domain: u32,
    /// Zenoh session id (hex).
    pub zid: String,
    /// Node id within the session.
    pub node_id: u32,
    /// Namespace, `/` for the root.
    pub namespace: String,
    pub name: String,
}

const ADMIN_SPACE: &str = "@ros2_lv";
/// The SROS enclave of a node without one.
const DEFAULT_ENCLAVE: &str = "/";

impl NodeName {
    fn head(&self, entity_id: u32, kind: &str) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{entity_id}/{kind}/{}/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            mangle(DEFAULT_ENCLAVE),
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The node's `NN` token.
    pub fn node_token(&self) -> String {
        self.head(self.node_id, "NN")
    }

    /// The `MP` token of publisher `entity_id` of this node.
    pub fn publisher_token(
        &self,
        entity_id: u32,
        topic: &str,
        dds_type: &str,
        hash: &str,
        qos: &Qos,
    ) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.head(entity_id, "MP"),
            mangle(topic),
            mangle(dds_type),
            mangle(hash),
            qos.keyexpr()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyexpr_matches_the_design_doc_example() {
        assert_eq!(
            topic_keyexpr(
                0,
                "/chatter",
                "std_msgs::msg::dds_::String_",
                "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
            ),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
    }

    #[test]
    fn tokens_match_rmw_zenoh_examples() {
        let n = NodeName {
            domain: 2,
            zid: "8b20917502ee955ac4476e0266340d5c".into(),
            node_id: 0,
            namespace: "/".into(),
            name: "talker".into(),
        };
        assert_eq!(
            n.node_token(),
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/0/NN/%/%/talker"
        );
        let qos = Qos {
            durability: Durability::Volatile,
            depth: 7,
        };
        assert_eq!(
            n.publisher_token(10, "/chatter", "std_msgs::msg::dds_::String_",
                "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18", &qos),
            "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
        );
        // tf_static as published by static_transform_publisher: TRANSIENT_LOCAL, depth 1.
        let latched = Qos {
            durability: Durability::TransientLocal,
            depth: 1,
        };
        assert_eq!(latched.keyexpr(), ":1:,1:,:,:,,");
    }

    #[test]
    fn names_are_checked() {
        assert!(validate_domain_id(0).is_ok());
        assert!(validate_domain_id(232).is_ok());
        let e = validate_domain_id(233).unwrap_err().to_string();
        assert!(e.contains("domain_id: 233: expected 0..=232"), "{e}");
        assert_eq!(normalize_prefix("/lab/hipponav/").unwrap(), "lab/hipponav");
        let e = normalize_prefix("hippo-nav").unwrap_err().to_string();
        assert!(e.contains("character '-'"), "{e}");
        assert!(normalize_prefix("").is_err());
        assert!(normalize_prefix("a//b").is_err());
        assert!(validate_token("robot_id", "1r").is_err());
        assert!(validate_token("robot_id", "r1").is_ok());
    }
}
