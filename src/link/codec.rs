//! MAVLink framing: cutting a byte stream into whole frames, and encoding/decoding them with
//! the `mavlink` crate's ardupilotmega dialect (which includes common). Pure.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader, SigningData};

const V2_MAGIC: u8 = 0xFD;
const V1_MAGIC: u8 = 0xFE;
const V2_HEADER: usize = 10;
const V1_HEADER: usize = 6;
const CRC: usize = 2;
const SIGNATURE: usize = 13;
const INCOMPAT_SIGNED: u8 = 0x01;

/// Collects bytes from a stream transport and hands out complete frames.
#[derive(Debug, Default)]
pub struct FrameSplitter {
    buf: Vec<u8>,
    skipped: u64,
}

impl FrameSplitter {
    /// Appends received bytes.
    pub fn push(&mut self, data: &[u8]) {
        self.buf.extend_from_slice(data);
    }

    /// Bytes dropped so far because they were not the start of a frame.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// The next complete frame (magic byte to CRC, plus signature when present), skipping
    /// bytes that cannot start one. CRCs are checked by [`decode`], not here.
    pub fn next_frame(&mut self) -> Option<Vec<u8>> {
        let Some(start) = self
            .buf
            .iter()
            .position(|&b| b == V2_MAGIC || b == V1_MAGIC)
        else {
            self.skipped += self.buf.len() as u64;
            self.buf.clear();
            return None;
        };
        if start > 0 {
            self.skipped += start as u64;
            self.buf.drain(..start);
        }
        if self.buf.len() < 3 {
            return None;
        }
        let len = self.buf[1] as usize;
        let total = if self.buf[0] == V2_MAGIC {
            let signed = self.buf[2] & INCOMPAT_SIGNED != 0;
            V2_HEADER + len + CRC + if signed { SIGNATURE } else { 0 }
        } else {
            V1_HEADER + len + CRC
        };
        if self.buf.len() < total {
            return None;
        }
        Some(self.buf.drain(..total).collect())
    }
}

/// A frame that could not be decoded (bad CRC, unknown message, truncated).
#[derive(Debug, thiserror::Error)]
#[error("undecodable MAVLink frame ({len} bytes): {why}")]
pub struct DecodeError {
    /// Frame length.
    pub len: usize,
    /// What the mavlink crate said.
    pub why: String,
}

/// Decodes one complete frame (v1 or v2).
pub fn decode(frame: &[u8]) -> Result<(MavHeader, MavMessage), DecodeError> {
    let mut r = MavlinkReader::new(frame);
    r.read_any_message::<MavMessage>().map_err(|e| DecodeError {
        len: frame.len(),
        why: e.to_string(),
    })
}

/// Encodes a message as a MAVLink 2 frame.
pub fn encode(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    encode_signed(header, msg, None)
}

/// Encodes a message as a MAVLink 2 frame, signed when `signing` is given.
pub fn encode_signed(
    header: MavHeader,
    msg: &MavMessage,
    signing: Option<&SigningData>,
) -> Vec<u8> {
    let mut out = Vec::with_capacity(80);
    // Writing into a Vec cannot fail.
    let _ = mavlink::write_v2_msg_signed(&mut out, header, msg, signing);
    out
}

/// A COMMAND_INT as the equivalent COMMAND_LONG (x and y as plain numbers, no frame), so
/// one handler serves both; the ACK protocol is the same.
pub fn command_int_as_long(
    c: &mavlink::dialects::ardupilotmega::COMMAND_INT_DATA,
) -> mavlink::dialects::ardupilotmega::COMMAND_LONG_DATA {
    mavlink::dialects::ardupilotmega::COMMAND_LONG_DATA {
        param1: c.param1,
        param2: c.param2,
        param3: c.param3,
        param4: c.param4,
        param5: c.x as f32,
        param6: c.y as f32,
        param7: c.z,
        command: c.command,
        target_system: c.target_system,
        target_component: c.target_component,
        confirmation: 0,
    }
}

/// A MAVLink char array (STATUSTEXT text, parameter id, value name) as a string, NUL padding
/// removed; invalid UTF-8 gives an empty string.
pub fn text<const N: usize>(c: &mavlink::types::CharArray<N>) -> String {
    c.to_str().unwrap_or("").trim_end_matches('\0').to_string()
}

/// True when the frame carries a MAVLink 2 signature.
pub fn is_signed(frame: &[u8]) -> bool {
    frame.first() == Some(&V2_MAGIC) && frame.get(2).is_some_and(|f| f & INCOMPAT_SIGNED != 0)
}

/// Decodes one frame and, with `signing`, checks its signature: a signed frame with a wrong
/// signature (or a replayed timestamp) is an error; unsigned frames pass when the signing
/// configuration allows them.
pub fn decode_verified(
    frame: &[u8],
    signing: Option<&SigningData>,
) -> Result<(MavHeader, MavMessage), DecodeError> {
    let mut r = MavlinkReader::new(frame);
    r.read_any_message_signed::<MavMessage>(signing)
        .map_err(|e| DecodeError {
            len: frame.len(),
            why: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega as apm;

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: apm::MavType::MAV_TYPE_QUADROTOR,
            autopilot: apm::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: apm::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: apm::MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    #[test]
    fn frames_survive_garbage_and_split_reads() {
        let h = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 7,
        };
        let f = encode(h, &hb());
        let mut stream = vec![0x00, 0x42];
        stream.extend_from_slice(&f);
        stream.extend_from_slice(&f);
        let mut s = FrameSplitter::default();
        let mut frames = Vec::new();
        for chunk in stream.chunks(5) {
            s.push(chunk);
            while let Some(fr) = s.next_frame() {
                frames.push(fr);
            }
        }
        assert_eq!(frames.len(), 2);
        assert_eq!(s.skipped(), 2);
        let (hdr, msg) = decode(&frames[1]).unwrap();
        assert_eq!((hdr.system_id, hdr.component_id, hdr.sequence), (1, 1, 7));
        assert_eq!(msg, hb());
    }

    #[test]
    fn signatures_are_made_and_checked() {
        use mavlink::SigningConfig;
        let ours = SigningData::from_config(SigningConfig::new([7; 32], 0, true, true));
        let theirs = SigningData::from_config(SigningConfig::new([7; 32], 1, true, true));
        let wrong = SigningData::from_config(SigningConfig::new([8; 32], 0, true, true));
        let f = encode_signed(MavHeader::default(), &hb(), Some(&theirs));
        assert!(is_signed(&f) && !is_signed(&encode(MavHeader::default(), &hb())));
        assert_eq!(decode_verified(&f, Some(&ours)).unwrap().1, hb());
        assert!(decode_verified(&f, Some(&wrong)).is_err());
        // Unsigned frames pass a configuration that allows them.
        assert!(decode_verified(&encode(MavHeader::default(), &hb()), Some(&ours)).is_ok());
    }

    #[test]
    fn a_corrupted_frame_is_an_error_not_a_panic() {
        let mut f = encode(MavHeader::default(), &hb());
        let n = f.len();
        f[n - 1] ^= 0xFF;
        assert!(decode(&f).is_err());
        assert!(decode(&[0xFD]).is_err());
    }
}
