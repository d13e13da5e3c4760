//! Bytes on the wire: CDR payloads, the per-sample attachment, publisher GIDs.
use crate::{Result, Ros2Error};
use serde::Serialize;

/// CDR little-endian with the 4-byte encapsulation header `00 01 00 00`
/// (what rmw_zenoh puts and expects), via the `cdr` crate.
pub fn cdr_le<T: Serialize>(what: &'static str, msg: &T) -> Result<Vec<u8>> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite).map_err(|e| Ros2Error::Cdr {
        what,
        msg: e.to_string(),
    })
}

/// Length of the attachment rmw_zenoh sends with every sample.
pub const ATTACHMENT_LEN: usize = 33;

/// The rmw_zenoh sample attachment: sequence number (int64 LE), source timestamp
/// (ns since the UNIX epoch, int64 LE), the publisher GID with its length as one
/// LEB128 byte (16). rmw_zenoh writes it with the zenoh-ext serializer; so do we.
pub fn attachment(sequence: i64, source_timestamp_ns: i64, gid: &[u8; 16]) -> Vec<u8> {
    zenoh_ext::z_serialize(&(sequence, source_timestamp_ns, *gid))
        .to_bytes()
        .into_owned()
}

/// The GID of an entity: XXH3-128 of its liveliness key expression, low 64 bits
/// then high 64 bits, little-endian (how rmw_zenoh derives it, so the GID seen in
/// samples equals the one ROS tools derive from the token).
pub fn gid_of_token(token: &str) -> [u8; 16] {
    let h = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
    let mut gid = [0u8; 16];
    gid[..8].copy_from_slice(&(h as u64).to_le_bytes());
    gid[8..].copy_from_slice(&((h >> 64) as u64).to_le_bytes());
    gid
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::*;

    #[test]
    fn attachment_layout() {
        let gid: [u8; 16] = std::array::from_fn(|i| i as u8 + 1);
        let a = attachment(7, 0x0102_0304_0506_0708, &gid);
        assert_eq!(a.len(), ATTACHMENT_LEN);
        assert_eq!(&a[..8], &7i64.to_le_bytes());
        assert_eq!(&a[8..16], &0x0102_0304_0506_0708i64.to_le_bytes());
        assert_eq!(a[16], 16);
        assert_eq!(&a[17..], &gid);
    }

    #[test]
    fn cdr_of_a_string_message() {
        // 4-byte header, u32 length including the NUL, bytes, NUL.
        let b = cdr_le("String", &StringMsg { data: "hi".into() }).unwrap();
        assert_eq!(b, [0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
    }

    #[test]
    fn cdr_aligns_doubles_after_the_header() {
        // Header (stamp 8 bytes, frame_id "map" = 4 + 4 bytes) then Pose: the first
        // f64 is aligned to 8 relative to the start of the payload after the header.
        let b = cdr_le(
            "PoseStamped",
            &PoseStamped {
                header: Header {
                    stamp: Time { sec: 1, nanosec: 2 },
                    frame_id: "map".into(),
                },
                pose: Pose::default(),
            },
        )
        .unwrap();
        // 4 header + 8 stamp + 4 len + 4 "map\0" = 20 → body offset 16, aligned.
        assert_eq!(b.len(), 4 + 16 + 7 * 8);
        assert_eq!(&b[4..8], &1i32.to_le_bytes());
        assert_eq!(&b[16..20], b"map\0");
        // w = 1.0 is the last double.
        assert_eq!(&b[b.len() - 8..], &1.0f64.to_le_bytes());
    }

    #[test]
    fn gid_is_stable_and_distinct() {
        let a = gid_of_token("@ros2_lv/0/abc/0/1/MP/%/%/n/%t/T/H/::,1:,:,:,,");
        let b = gid_of_token("@ros2_lv/0/abc/0/2/MP/%/%/n/%t/T/H/::,1:,:,:,,");
        assert_ne!(a, b);
        assert_eq!(
            a,
            gid_of_token("@ros2_lv/0/abc/0/1/MP/%/%/n/%t/T/H/::,1:,:,:,,")
        );
    }
}
