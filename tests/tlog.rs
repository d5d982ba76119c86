//! A `.tlog` written by the companion is read back by the mavlink crate's file reader.

use avoharvest::tlog::TlogWriter;
use mavlink::dialects::ardupilotmega::{self as apm, MavMessage};
use mavlink::error::MessageReadError;
use mavlink::{MavConnection, MavHeader};

fn frame(seq: u8, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::new();
    let header = MavHeader {
        system_id: 1,
        component_id: 191,
        sequence: seq,
    };
    mavlink::write_v2_msg(&mut buf, header, msg).expect("encode");
    buf
}

#[test]
fn tlog_reads_back_with_the_mavlink_crate() {
    let dir = std::env::temp_dir().join(format!("avoharvest-tlog-{}", std::process::id()));
    let path = dir.join("sub/flight.tlog");
    let mut msgs = Vec::new();
    for i in 0..200u32 {
        msgs.push(MavMessage::ATTITUDE(apm::ATTITUDE_DATA {
            time_boot_ms: 1000 + i * 20,
            roll: 0.01 * i as f32,
            pitch: -0.02,
            yaw: 1.5,
            rollspeed: 0.0,
            pitchspeed: 0.0,
            yawspeed: 0.1,
        }));
        if i % 50 == 0 {
            msgs.push(MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: apm::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot: apm::MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: apm::MavModeFlag::empty(),
                system_status: apm::MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }));
        }
    }
    {
        let mut log = TlogWriter::create(&path).unwrap();
        // Realistic timestamps: December 2026, 20 ms apart.
        let t0: u64 = 1_797_000_000_000_000;
        for (i, m) in msgs.iter().enumerate() {
            log.record(t0 + i as u64 * 20_000, &frame(i as u8, m))
                .unwrap();
        }
        log.flush().unwrap();
        assert_eq!(log.packets(), msgs.len() as u64);
    }
    let conn = mavlink::connect::<MavMessage>(&format!("file:{}", path.display())).unwrap();
    let mut back = Vec::new();
    loop {
        match conn.recv() {
            Ok((h, m)) => {
                assert_eq!((h.system_id, h.component_id), (1, 191));
                back.push(m);
            }
            Err(MessageReadError::Io(e)) if e.kind() == std::io::ErrorKind::UnexpectedEof => break,
            Err(e) => panic!("read error: {e}"),
        }
    }
    assert_eq!(back, msgs);
    std::fs::remove_dir_all(&dir).ok();
}
