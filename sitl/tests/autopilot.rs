//! The mock autopilot as a ground station sees it, over its TCP port: a healthy SYS_STATUS,
//! MAVLink FTP refused at once, its parameters over the PARAM protocol, and every TCP client
//! served.

use avoharvest::link::codec::{decode, encode, text};
use avoharvest::link::flavour::Flavour;
use avoharvest::link::transport::{self, Transport};
use avoharvest_sitl::autopilot::{self, AutopilotConfig, AutopilotHandle};
use mavlink::dialects::ardupilotmega::{self as apm, MavCmd, MavMessage, MavResult};
use mavlink::MavHeader;
use std::collections::BTreeMap;
use std::time::Duration;
use tokio::time::{sleep, timeout, Instant};

/// The ground station's identity (MAVProxy's defaults: system 255, component 230).
const GCS_SYSTEM: u8 = 255;
const GCS_COMPONENT: u8 = 230;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A mock autopilot listening on a fresh TCP port, and that port.
async fn mock(flavour: Flavour) -> (AutopilotHandle, u16) {
    let port = free_port();
    let cfg = AutopilotConfig::new(flavour, format!("tcpin:127.0.0.1:{port}").parse().unwrap());
    (autopilot::spawn(cfg).await.unwrap(), port)
}

/// A TCP client of the mock, returned once the mock's HEARTBEAT has arrived (frames sent
/// before the connection is up would be dropped).
async fn client(port: u16) -> Transport {
    let mut t = transport::open(&format!("tcpout:127.0.0.1:{port}").parse().unwrap())
        .await
        .unwrap();
    recv(&mut t, 5.0, |h, m| {
        (h.component_id == 1 && matches!(m, MavMessage::HEARTBEAT(_))).then_some(())
    })
    .await;
    t
}

async fn send(t: &Transport, msg: &MavMessage) {
    let h = MavHeader {
        system_id: u32::from(GCS_SYSTEM),
        component_id: GCS_COMPONENT,
        sequence: 0,
    };
    t.tx.send(encode(h, msg)).await.unwrap();
}

/// Receives until `want` matches, within `secs`.
async fn recv<T>(
    t: &mut Transport,
    secs: f64,
    mut want: impl FnMut(&MavHeader, &MavMessage) -> Option<T>,
) -> T {
    timeout(Duration::from_secs_f64(secs), async {
        loop {
            let f = t.rx.recv().await.expect("the link closed");
            if let Ok((h, m)) = decode(&f) {
                if let Some(v) = want(&h, &m) {
                    return v;
                }
            }
        }
    })
    .await
    .expect("expected message did not arrive")
}

/// Everything the mock (component 1) sends in the next `secs` that `want` picks.
async fn collect<T>(
    t: &mut Transport,
    secs: f64,
    mut want: impl FnMut(&MavHeader, &MavMessage) -> Option<T>,
) -> Vec<T> {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut out = Vec::new();
    while let Ok(Some(f)) =
        timeout(end.saturating_duration_since(Instant::now()), t.rx.recv()).await
    {
        if let Ok((h, m)) = decode(&f) {
            if let Some(v) = want(&h, &m) {
                out.push(v);
            }
        }
    }
    out
}

fn command(cmd: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command: cmd,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

fn sys_status(h: &MavHeader, m: &MavMessage) -> Option<apm::SYS_STATUS_DATA> {
    match m {
        MavMessage::SYS_STATUS(s) if h.component_id == 1 => Some(s.clone()),
        _ => None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sys_status_reports_a_healthy_copter_and_no_fence() {
    use apm::MavSysStatusSensor as S;
    let (mock, port) = mock(Flavour::ArduPilot).await;
    let mut gcs = client(port).await;
    let sys_status_id = <apm::SYS_STATUS_DATA as mavlink::MessageData>::ID as f32;
    send(
        &gcs,
        &command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            sys_status_id,
            100_000.0,
        ),
    )
    .await;
    let s = recv(&mut gcs, 3.0, sys_status).await;
    let (present, enabled, health) = (
        s.onboard_control_sensors_present,
        s.onboard_control_sensors_enabled,
        s.onboard_control_sensors_health,
    );
    // Whatever is there is on and healthy.
    assert_eq!(enabled, present);
    assert!(
        health.contains(present),
        "unhealthy: {:?}",
        present - health
    );
    let essential = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | S::MAV_SYS_STATUS_SENSOR_3D_MAG
        | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | S::MAV_SYS_STATUS_SENSOR_GPS
        | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | S::MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        | S::MAV_SYS_STATUS_AHRS
        | S::MAV_SYS_STATUS_SENSOR_BATTERY
        | S::MAV_SYS_STATUS_PREARM_CHECK;
    assert!(
        present.contains(essential),
        "missing {:?}",
        essential - present
    );
    // No fence, and, as on ArduPilot, one that has not failed: MAVProxy's fence module says
    // "fence breach" when the geofence health bit is clear, present or not.
    assert!(!present.intersects(S::MAV_SYS_STATUS_GEOFENCE));
    assert!(health.contains(S::MAV_SYS_STATUS_GEOFENCE));
    // The only health bits beyond what is present are absent subsystems that have not
    // failed (MAVProxy's warning module checks TERR and AS health too).
    assert_eq!(
        health - present,
        S::MAV_SYS_STATUS_GEOFENCE
            | S::MAV_SYS_STATUS_TERRAIN
            | S::MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    );
    assert!(s.onboard_control_sensors_present_extended.is_empty());
    // MAVProxy's console announces "Critical failure" for these.
    assert_eq!((s.errors_count1, s.errors_count2), (0, 0));
    // The battery fields as before.
    assert_eq!(s.battery_remaining, 100);
    assert_eq!(s.voltage_battery, 25_200);
    assert_eq!(s.current_battery, 200);

    // A failing pre-arm check (battery below the arming minimum) shows, and nothing else.
    mock.set_battery(10.0);
    let low = recv(&mut gcs, 3.0, |h, m| {
        sys_status(h, m).filter(|s| s.battery_remaining == 10)
    })
    .await;
    assert_eq!(
        low.onboard_control_sensors_health,
        health - S::MAV_SYS_STATUS_PREARM_CHECK
    );
}

/// An FTP request payload: seq_number, session, opcode, size, then the data from byte 12.
fn ftp_request(seq: u16, opcode: apm::MavFtpOpcode, data: &[u8]) -> MavMessage {
    let mut payload = [0u8; 251];
    payload[..2].copy_from_slice(&seq.to_le_bytes());
    payload[3] = opcode as u8;
    payload[4] = data.len() as u8;
    payload[12..12 + data.len()].copy_from_slice(data);
    MavMessage::FILE_TRANSFER_PROTOCOL(apm::FILE_TRANSFER_PROTOCOL_DATA {
        target_network: 0,
        // MAVProxy's default target component is 0 (broadcast).
        target_system: 1,
        target_component: 0,
        payload,
    })
}

/// The mock's FTP reply addressed to us: (seq_number, opcode, size, req_opcode, data[0]).
fn ftp_reply(h: &MavHeader, m: &MavMessage) -> Option<(u16, u8, u8, u8, u8)> {
    match m {
        MavMessage::FILE_TRANSFER_PROTOCOL(f)
            if h.component_id == 1
                && (f.target_system, f.target_component) == (GCS_SYSTEM, GCS_COMPONENT) =>
        {
            let p = &f.payload;
            Some((u16::from_le_bytes([p[0], p[1]]), p[3], p[4], p[5], p[12]))
        }
        _ => None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ftp_parameter_download_is_refused_at_once() {
    use apm::MavFtpOpcode as Op;
    let (_mock, port) = mock(Flavour::ArduPilot).await;
    let mut gcs = client(port).await;
    // What MAVProxy's `param ftp` sends: TerminateSession, then OpenFileRO of the file.
    send(
        &gcs,
        &ftp_request(40, Op::MAV_FTP_OPCODE_TERMINATESESSION, b""),
    )
    .await;
    let ack = recv(&mut gcs, 1.0, ftp_reply).await;
    assert_eq!(ack, (41, 128, 0, 1, 0), "TerminateSession is ACKed");
    send(
        &gcs,
        &ftp_request(
            41,
            Op::MAV_FTP_OPCODE_OPENFILERO,
            b"@PARAM/param.pck?withdefaults=1",
        ),
    )
    .await;
    let nak = recv(&mut gcs, 1.0, ftp_reply).await;
    assert_eq!(
        nak,
        (
            42,
            129,
            1,
            4,
            apm::MavFtpErr::MAV_FTP_ERR_FILENOTFOUND as u8
        ),
        "OpenFileRO gets NAK FileNotFound"
    );
}

/// Every PARAM_VALUE from the mock: (name, value, count, index).
fn param_value(h: &MavHeader, m: &MavMessage) -> Option<(String, f32, u16, u16)> {
    match m {
        MavMessage::PARAM_VALUE(p) if h.component_id == 1 => Some((
            text(&p.param_id),
            p.param_value,
            p.param_count,
            p.param_index,
        )),
        _ => None,
    }
}

fn list_to(component: u8) -> MavMessage {
    MavMessage::PARAM_REQUEST_LIST(apm::PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: component,
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn param_request_list_gets_every_parameter_once_with_consistent_count_and_index() {
    for flavour in [Flavour::ArduPilot, Flavour::Px4] {
        let (_mock, port) = mock(flavour).await;
        let mut gcs = client(port).await;
        // The companion's request is not the mock's to answer; a broadcast one is.
        send(&gcs, &list_to(191)).await;
        send(&gcs, &list_to(0)).await;
        let got = collect(&mut gcs, 1.0, param_value).await;
        assert!(!got.is_empty(), "{flavour:?}: no PARAM_VALUE");
        let count = got[0].2;
        let mut by_index = BTreeMap::new();
        for (name, _, n, i) in &got {
            assert_eq!(*n, count, "{flavour:?}: {name}: param_count");
            assert!(
                by_index.insert(*i, name.clone()).is_none(),
                "{flavour:?}: {name} twice"
            );
        }
        let indices: Vec<u16> = by_index.keys().copied().collect();
        assert_eq!(
            indices,
            (0..count).collect::<Vec<_>>(),
            "{flavour:?}: indices"
        );
        let names: std::collections::BTreeSet<_> = by_index.values().collect();
        assert_eq!(names.len(), usize::from(count), "{flavour:?}: names unique");
        // Addressed to the autopilot itself: the same list again.
        send(&gcs, &list_to(1)).await;
        assert_eq!(collect(&mut gcs, 1.0, param_value).await.len(), got.len());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parameters_read_by_name_and_index_and_set_is_stored_and_echoed() {
    let (_mock, port) = mock(Flavour::ArduPilot).await;
    let mut gcs = client(port).await;
    let read = |name: &str, index: i16| {
        MavMessage::PARAM_REQUEST_READ(apm::PARAM_REQUEST_READ_DATA {
            param_index: index,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
        })
    };
    let set = |component: u8, value: f32| {
        MavMessage::PARAM_SET(apm::PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: component,
            param_id: "WPNAV_SPEED".into(),
            param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    };
    let named = |want: &'static str| {
        move |h: &MavHeader, m: &MavMessage| param_value(h, m).filter(|p| p.0 == want)
    };
    send(&gcs, &read("RTL_ALT", -1)).await;
    assert_eq!(recv(&mut gcs, 1.0, named("RTL_ALT")).await.1, 500.0);
    send(&gcs, &read("", 0)).await;
    let first = recv(&mut gcs, 1.0, param_value).await;
    assert_eq!(
        (first.0.as_str(), first.1, first.3),
        ("SYSID_THISMAV", 1.0, 0)
    );
    // A set is stored and echoed; read back it holds.
    send(&gcs, &set(1, 750.0)).await;
    assert_eq!(recv(&mut gcs, 1.0, named("WPNAV_SPEED")).await.1, 750.0);
    // One for the companion is not the mock's.
    send(&gcs, &set(191, 900.0)).await;
    send(&gcs, &read("WPNAV_SPEED", -1)).await;
    assert_eq!(recv(&mut gcs, 1.0, named("WPNAV_SPEED")).await.1, 750.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_tcp_client_is_served() {
    let (_mock, port) = mock(Flavour::ArduPilot).await;
    // `client` returns once each has heard a HEARTBEAT.
    let mut first = client(port).await;
    let mut second = client(port).await;
    let attitude_id = <apm::ATTITUDE_DATA as mavlink::MessageData>::ID as f32;
    send(
        &second,
        &command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, attitude_id, 100_000.0),
    )
    .await;
    let ack = |h: &MavHeader, m: &MavMessage| match m {
        MavMessage::COMMAND_ACK(a)
            if h.component_id == 1 && a.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL =>
        {
            Some(a.result)
        }
        _ => None,
    };
    assert_eq!(
        recv(&mut second, 2.0, ack).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    // The first still hears everything, the stream the second asked for included.
    recv(&mut first, 2.0, |h, m| {
        (h.component_id == 1 && matches!(m, MavMessage::ATTITUDE(_))).then_some(())
    })
    .await;
    // One leaving does not end the other's service.
    drop(first);
    sleep(Duration::from_millis(200)).await;
    recv(&mut second, 2.0, |h, m| {
        (h.component_id == 1 && matches!(m, MavMessage::HEARTBEAT(_))).then_some(())
    })
    .await;
}

/// ATTITUDE's `time_boot_ms`, from the mock.
fn attitude_ms(h: &MavHeader, m: &MavMessage) -> Option<u32> {
    match m {
        MavMessage::ATTITUDE(a) if h.component_id == 1 => Some(a.time_boot_ms),
        _ => None,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rebooted_autopilot_is_silent_then_back_as_after_a_boot() {
    let (mock, port) = mock(Flavour::ArduPilot).await;
    let mut t = client(port).await;
    let attitude_id = <apm::ATTITUDE_DATA as mavlink::MessageData>::ID as f32;
    let ask = command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, attitude_id, 100_000.0);
    send(&t, &ask).await;
    // Up long enough that a clock started afresh is told apart.
    let before = recv(&mut t, 5.0, |h, m| {
        attitude_ms(h, m).filter(|&ms| ms > 2_500)
    })
    .await;
    let at = Instant::now();
    mock.reboot(1.5);
    sleep(Duration::from_millis(100)).await;
    // Silent: its port closed, nothing sent (what was queued before is drained first).
    let heard = collect(&mut t, 1.0, |h, _| (h.component_id == 1).then_some(())).await;
    assert!(heard.is_empty(), "{} frames while rebooting", heard.len());
    // Back (the client reconnects by itself): the pilot's mode, sequence numbers afresh.
    let (mode, seq) = recv(&mut t, 3.0, |h, m| match m {
        MavMessage::HEARTBEAT(hb) if h.component_id == 1 => Some((hb.custom_mode, h.sequence)),
        _ => None,
    })
    .await;
    assert_eq!(mode, Flavour::ArduPilot.hold_mode());
    assert!(seq < 10, "sequence {seq} after a boot");
    // No telemetry until asked again; then its clock counts from the boot.
    let unasked = collect(&mut t, 1.2, attitude_ms).await;
    assert!(unasked.is_empty(), "ATTITUDE before it was asked for");
    send(&t, &ask).await;
    let after = recv(&mut t, 2.0, attitude_ms).await;
    // A clock that ran on would read `before` plus the time since (give or take a frame's
    // age); this one went back by the 2.5 s it had been up and more.
    let ran_on = u128::from(before) + at.elapsed().as_millis();
    assert!(
        u128::from(after) + 2_000 < ran_on,
        "{after} ms after the boot; {ran_on} ms had it run on"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_companion_connection_closes_and_a_new_one_is_served_at_once() {
    use tokio::io::AsyncReadExt;
    let (mock, port) = mock(Flavour::ArduPilot).await;
    let mut conn = tokio::net::TcpStream::connect(("127.0.0.1", port))
        .await
        .unwrap();
    let mut buf = [0u8; 512];
    assert!(conn.read(&mut buf).await.unwrap() > 0, "no heartbeat");
    mock.drop_companion();
    // The mock closes it: the reads end (after what was in flight).
    timeout(Duration::from_secs(2), async {
        while conn.read(&mut buf).await.is_ok_and(|n| n > 0) {}
    })
    .await
    .expect("the connection was not closed");
    // The port takes a new connection within a moment and serves it.
    let mut again = None;
    for _ in 0..40 {
        if let Ok(c) = tokio::net::TcpStream::connect(("127.0.0.1", port)).await {
            again = Some(c);
            break;
        }
        sleep(Duration::from_millis(50)).await;
    }
    let mut again = again.expect("the port did not open again");
    let n = timeout(Duration::from_secs(2), again.read(&mut buf))
        .await
        .expect("nothing on the new connection")
        .unwrap();
    assert!(n > 0);
}
