//! The companion's link against the mock autopilot, over real loopback sockets.

use avoharvest::config::{Config, LinkConfig};
use avoharvest::harvest::guard::HoverGuard;
use avoharvest::link::codec::{decode, encode, text};
use avoharvest::link::driver::load_signing_key;
use avoharvest::link::flavour::Flavour;
use avoharvest::link::safety::StopReason;
use avoharvest::link::{self, Event, LinkHandle, OperatorRequest};
use avoharvest::mission::reposition::reposition;
use avoharvest::params::Params;
use avoharvest::time::system_clock;
use avoharvest::tlog::TlogWriter;
use avoharvest_sitl::autopilot::{self, AutopilotConfig, AutopilotHandle, Faults};
use mavlink::dialects::ardupilotmega::{self as apm, MavCmd, MavMessage, MavResult};
use mavlink::MavHeader;
use nalgebra::Vector3;
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::sync::{broadcast, mpsc};
use tokio::time::{sleep, timeout, Instant};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn link_cfg(port: u16) -> LinkConfig {
    let mut c = Config::builtin().unwrap().link;
    c.fc = format!("tcpout:127.0.0.1:{port}");
    c.heartbeat_timeout_s = 1.5;
    c.tlog_dir = None;
    c.params_file = None;
    c
}

struct Rig {
    mock: AutopilotHandle,
    link: LinkHandle,
    gcs: Option<UdpSocket>,
}

async fn rig(
    flavour: Flavour,
    legacy: bool,
    with_gcs: bool,
    operator: Option<mpsc::Sender<OperatorRequest>>,
) -> Rig {
    rig_with(flavour, legacy, with_gcs, operator, |_| {}).await
}

async fn rig_with(
    flavour: Flavour,
    legacy: bool,
    with_gcs: bool,
    operator: Option<mpsc::Sender<OperatorRequest>>,
    tweak: impl FnOnce(&mut LinkConfig),
) -> Rig {
    let port = free_port();
    let (mock, gcs) = spawn_mock(flavour, port, legacy, with_gcs).await;
    let mut lc = link_cfg(port);
    tweak(&mut lc);
    let link = link::start(system_clock(), &lc, Params::defaults(), None, operator)
        .await
        .unwrap();
    wait_until(5.0, || link.status().link_up).await;
    Rig { mock, link, gcs }
}

/// A mock autopilot serving the companion on tcp `port`, with a ground-station socket that
/// receives its GCS traffic when `with_gcs`.
async fn spawn_mock(
    flavour: Flavour,
    port: u16,
    legacy: bool,
    with_gcs: bool,
) -> (AutopilotHandle, Option<UdpSocket>) {
    let mut cfg = AutopilotConfig::new(flavour, format!("tcpin:127.0.0.1:{port}").parse().unwrap());
    cfg.message_interval_supported = !legacy;
    let gcs = if with_gcs {
        let s = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        cfg.gcs = vec![format!("udpout:{}", s.local_addr().unwrap())
            .parse()
            .unwrap()];
        Some(s)
    } else {
        None
    };
    (autopilot::spawn(cfg).await.unwrap(), gcs)
}

async fn wait_until(secs: f64, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    while !f() {
        assert!(Instant::now() < end, "condition not met within {secs} s");
        sleep(Duration::from_millis(20)).await;
    }
}

async fn next_event(
    rx: &mut broadcast::Receiver<Event>,
    secs: f64,
    want: impl Fn(&Event) -> bool,
) -> Event {
    timeout(Duration::from_secs_f64(secs), async {
        loop {
            match rx.recv().await {
                Ok(e) if want(&e) => return e,
                Ok(_) | Err(broadcast::error::RecvError::Lagged(_)) => {}
                Err(e) => panic!("event channel: {e}"),
            }
        }
    })
    .await
    .expect("event did not arrive in time")
}

/// Arms, takes off to 5 m and hands control to the companion, holding where it is.
async fn airborne_in_control(r: &Rig) {
    let f = r.mock.flavour();
    if f == Flavour::ArduPilot {
        r.link.set_mode(f.offboard_mode()).await.unwrap();
    }
    r.link.arm().await.unwrap();
    r.link.takeoff(5.0).await.unwrap();
    wait_until(15.0, || r.mock.state().pos.z < -4.8).await;
    let p = r.link.latest_position().unwrap().ned_m;
    r.link.take_control(p, 0.0).await.unwrap();
    wait_until(2.0, || r.link.status().in_control).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn learns_identity_and_gets_the_requested_streams() {
    let r = rig(Flavour::ArduPilot, false, false, None).await;
    let s = r.link.status();
    assert_eq!(
        (s.system_id, s.flavour),
        (Some(1), Some(Flavour::ArduPilot))
    );
    // Nothing is streamed until asked; then every stream runs near its rate.
    wait_until(8.0, || {
        let s = r.link.status();
        s.rates_hz
            .iter()
            .any(|(n, hz)| *n == "ATTITUDE" && *hz >= 45.0)
            && s.rates_hz
                .iter()
                .any(|(n, hz)| *n == "LOCAL_POSITION_NED" && *hz >= 18.0)
    })
    .await;
    assert_eq!(r.mock.state().stream_hz.len(), 5);
    assert!(!r.link.status().legacy_streams);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn falls_back_to_request_data_stream() {
    let r = rig(Flavour::ArduPilot, true, false, None).await;
    wait_until(8.0, || r.link.status().legacy_streams).await;
    wait_until(8.0, || {
        r.link
            .status()
            .rates_hz
            .iter()
            .any(|(n, hz)| *n == "ATTITUDE" && *hz >= 45.0)
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn re_requests_streams_a_ground_station_reset() {
    let r = rig(Flavour::ArduPilot, false, false, None).await;
    wait_until(8.0, || r.mock.state().stream_hz.len() == 5).await;
    let before = r.link.status().stream_requests;
    r.mock.reset_streams();
    wait_until(10.0, || {
        r.link.status().stream_requests > before && r.mock.state().stream_hz.len() == 5
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn flies_guided_and_repositions_with_a_bounded_step() {
    let r = rig(Flavour::ArduPilot, false, false, None).await;
    airborne_in_control(&r).await;
    // 3 m asked, AVO_STEP_MAX = 1 m flown.
    let rep = reposition(&r.link, Vector3::new(3.0, 0.0, 0.0), 0.0, 20.0)
        .await
        .unwrap();
    assert!((rep.applied_m.norm() - 1.0).abs() < 1e-9, "{rep:?}");
    assert!(rep.residual_m.norm() <= 0.05, "{rep:?}");
    assert!(r.mock.state().setpoints > 20);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn link_cut_is_detected_setpoints_stop_and_control_does_not_resume() {
    let r = rig(Flavour::ArduPilot, false, false, None).await;
    airborne_in_control(&r).await;
    let mut ev = r.link.events();
    let cut_at = Instant::now();
    r.mock.set_faults(Faults {
        cut: true,
        ..Faults::default()
    });
    next_event(&mut ev, 3.0, |e| *e == Event::Stopped(StopReason::LinkLost)).await;
    let detected = cut_at.elapsed().as_secs_f64();
    assert!(detected <= 1.5 + 1.2, "detected after {detected} s");
    assert!(!r.link.status().in_control);
    r.mock.set_faults(Faults::default());
    next_event(&mut ev, 3.0, |e| matches!(e, Event::Connected { .. })).await;
    let n = r.mock.state().setpoints;
    sleep(Duration::from_millis(800)).await;
    assert_eq!(
        r.mock.state().setpoints,
        n,
        "setpoints resumed without an operator command"
    );
    assert!(!r.link.status().in_control);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pilot_mode_change_stops_commanding_within_100_ms() {
    let r = rig(Flavour::ArduPilot, false, false, None).await;
    airborne_in_control(&r).await;
    let mut ev = r.link.events();
    let loiter = Flavour::ArduPilot.hold_mode();
    r.mock.pilot_mode(loiter);
    next_event(&mut ev, 3.0, |e| {
        matches!(e, Event::Stopped(StopReason::PilotTakeover { .. }))
    })
    .await;
    sleep(Duration::from_millis(300)).await;
    let s = r.mock.state();
    let hb = s
        .mode_heartbeats_s
        .iter()
        .rev()
        .find(|(m, _)| *m == loiter)
        .unwrap()
        .1;
    let last = s.last_setpoint_s.unwrap();
    assert!(
        last - hb <= 0.1,
        "last setpoint {:.3} s after the mode heartbeat",
        last - hb
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn low_battery_stops_commanding() {
    let r = rig(Flavour::ArduPilot, false, false, None).await;
    airborne_in_control(&r).await;
    let mut ev = r.link.events();
    r.mock.set_battery(20.0);
    next_event(&mut ev, 3.0, |e| {
        *e == Event::Stopped(StopReason::LowBattery { percent: 20 })
    })
    .await;
    assert!(!r.link.status().in_control);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hover_guard_reports_drift() {
    let r = rig(Flavour::ArduPilot, false, false, None).await;
    airborne_in_control(&r).await;
    let p = r.link.latest_position().unwrap().ned_m;
    let tol = r.link.param("AVO_HOVER_TOL");
    let mut guard = HoverGuard::new(p, tol);
    assert_eq!(guard.engage(&p), Ok(()));
    // A GPS glitch moves the estimate 30 cm: more than AVO_HOVER_TOL.
    r.mock.gps_glitch(Vector3::new(0.3, 0.0, 0.0), 2.0);
    let mut alarm = None;
    wait_until(3.0, || {
        if let Some(pos) = r.link.latest_position() {
            alarm = alarm.or(guard.check(&pos.ned_m));
        }
        alarm.is_some()
    })
    .await;
    assert!(alarm.unwrap() > tol);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_offboard_needs_setpoints_first_and_commands_survive_loss_and_latency() {
    // Lossy link: a longer heartbeat timeout keeps single lost heartbeats from reading as a
    // link loss; the commands below must get through on retries.
    let r = rig_with(Flavour::Px4, false, false, None, |c| {
        c.heartbeat_timeout_s = 5.0
    })
    .await;
    // Switching to OFFBOARD without setpoints streaming is refused, as PX4 does.
    let err = r
        .link
        .set_mode(Flavour::Px4.offboard_mode())
        .await
        .unwrap_err();
    assert!(err.to_string().contains("DENIED"), "{err}");
    r.mock.set_faults(Faults {
        loss: 0.05,
        latency_ms: 150,
        cut: false,
        lose_takeoff_ack: false,
    });
    airborne_in_control(&r).await;
    assert!(Flavour::Px4.is_offboard(r.mock.state().custom_mode));
    // Stopping the setpoints trips PX4's offboard-loss failsafe.
    r.link.release_control().unwrap();
    wait_until(3.0, || {
        r.mock.state().custom_mode == Flavour::Px4.hold_mode()
    })
    .await;
}

async fn gcs_send(sock: &UdpSocket, to: std::net::SocketAddr, sysid: u8, msg: &MavMessage) {
    let h = MavHeader {
        system_id: u32::from(sysid),
        component_id: 190,
        sequence: 0,
    };
    sock.send_to(&encode(h, msg), to).await.unwrap();
}

/// Receives from the mock's GCS link until `want` matches; returns it and the mock's address.
async fn gcs_recv<T>(
    sock: &UdpSocket,
    secs: f64,
    mut want: impl FnMut(&MavHeader, &MavMessage) -> Option<T>,
) -> (T, std::net::SocketAddr) {
    let mut buf = vec![0u8; 2048];
    timeout(Duration::from_secs_f64(secs), async {
        loop {
            let (n, from) = sock.recv_from(&mut buf).await.unwrap();
            if let Ok((h, m)) = decode(&buf[..n]) {
                if let Some(t) = want(&h, &m) {
                    return (t, from);
                }
            }
        }
    })
    .await
    .expect("expected message did not arrive")
}

fn command(cmd: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command: cmd,
        target_system: 1,
        target_component: 191,
        ..Default::default()
    })
}

fn ack_for(cmd: MavCmd) -> impl FnMut(&MavHeader, &MavMessage) -> Option<MavResult> {
    move |h, m| match m {
        MavMessage::COMMAND_ACK(a) if h.component_id == 191 && a.command as u32 == cmd as u32 => {
            Some(a.result)
        }
        _ => None,
    }
}

/// Throws away what the GCS socket holds: a ground station reads all the time, a test only
/// now and then, and a full socket buffer would drop the answer it is about to wait for.
fn gcs_drain(sock: &UdpSocket) {
    let mut buf = vec![0u8; 2048];
    while sock.try_recv_from(&mut buf).is_ok() {}
}

/// Sends an operator command from GCS system `sysid` and returns the companion's first answer.
async fn gcs_command(
    gcs: &UdpSocket,
    to: std::net::SocketAddr,
    sysid: u8,
    cmd: MavCmd,
    p1: f32,
    p2: f32,
) -> MavResult {
    gcs_drain(gcs);
    gcs_send(gcs, to, sysid, &command(cmd, p1, p2)).await;
    gcs_recv(gcs, 3.0, ack_for(cmd)).await.0
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ground_station_commands_are_answered_through_the_autopilot() {
    let (op_tx, mut op_rx) = mpsc::channel(4);
    let r = rig(Flavour::ArduPilot, false, true, Some(op_tx)).await;
    let gcs = r.gcs.as_ref().unwrap();
    // The GCS sees the companion's heartbeat routed by the autopilot.
    let (_, mock_addr) = gcs_recv(gcs, 3.0, |h, m| match m {
        MavMessage::HEARTBEAT(hb)
            if h.component_id == 191 && hb.mavtype == apm::MavType::MAV_TYPE_ONBOARD_CONTROLLER =>
        {
            Some(())
        }
        _ => None,
    })
    .await;
    // Start: the engine accepts, the GCS sees IN_PROGRESS, then ACCEPTED.
    tokio::spawn(async move {
        if let Some(req) = op_rx.recv().await {
            assert_eq!((req.mission, req.max_fruits), (0, 3));
            let _ = req
                .reply
                .send((MavResult::MAV_RESULT_ACCEPTED, "harvest started".into()));
        }
    });
    assert_eq!(
        gcs_command(gcs, mock_addr, 255, MavCmd::MAV_CMD_USER_1, 0.0, 3.0).await,
        MavResult::MAV_RESULT_IN_PROGRESS
    );
    let (res, _) = gcs_recv(gcs, 3.0, ack_for(MavCmd::MAV_CMD_USER_1)).await;
    assert_eq!(res, MavResult::MAV_RESULT_ACCEPTED);
    // Abort.
    let mut ev = r.link.events();
    assert_eq!(
        gcs_command(gcs, mock_addr, 255, MavCmd::MAV_CMD_USER_2, 0.0, 0.0).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    next_event(&mut ev, 2.0, |e| *e == Event::Stopped(StopReason::Abort)).await;
    // COMMAND_INT gets the same treatment as COMMAND_LONG.
    let int = MavMessage::COMMAND_INT(apm::COMMAND_INT_DATA {
        command: MavCmd::MAV_CMD_USER_2,
        target_system: 1,
        target_component: 191,
        ..Default::default()
    });
    gcs_send(gcs, mock_addr, 255, &int).await;
    let (res, _) = gcs_recv(gcs, 3.0, ack_for(MavCmd::MAV_CMD_USER_2)).await;
    assert_eq!(res, MavResult::MAV_RESULT_ACCEPTED);
    // A system that is not a configured ground station is refused, not ignored.
    assert_eq!(
        gcs_command(gcs, mock_addr, 42, MavCmd::MAV_CMD_USER_1, 0.0, 0.0).await,
        MavResult::MAV_RESULT_DENIED
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_camera_or_servos_a_start_is_denied_with_a_reason() {
    let r = rig(Flavour::ArduPilot, false, true, None).await;
    let gcs = r.gcs.as_ref().unwrap();
    let (_, mock_addr) = gcs_recv(gcs, 3.0, |h, _| (h.component_id == 1).then_some(())).await;
    assert_eq!(
        gcs_command(gcs, mock_addr, 255, MavCmd::MAV_CMD_USER_1, 0.0, 0.0).await,
        MavResult::MAV_RESULT_DENIED
    );
    let (text, _) = gcs_recv(gcs, 3.0, |h, m| match m {
        MavMessage::STATUSTEXT(t) if h.component_id == 191 => Some(text(&t.text)),
        _ => None,
    })
    .await;
    assert!(text.contains("cannot harvest"), "{text}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parameters_list_set_and_refuse() {
    let r = rig(Flavour::ArduPilot, false, true, None).await;
    let gcs = r.gcs.as_ref().unwrap();
    let (_, mock_addr) = gcs_recv(gcs, 3.0, |h, _| (h.component_id == 1).then_some(())).await;
    gcs_send(
        gcs,
        mock_addr,
        255,
        &MavMessage::PARAM_REQUEST_LIST(apm::PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 191,
        }),
    )
    .await;
    let mut seen = std::collections::BTreeSet::new();
    let n = avoharvest::params::SPECS.len();
    while seen.len() < n {
        let (i, _) = gcs_recv(gcs, 3.0, |h, m| match m {
            MavMessage::PARAM_VALUE(p) if h.component_id == 191 => Some(p.param_index),
            _ => None,
        })
        .await;
        seen.insert(i);
    }
    let set = |v: f32| {
        MavMessage::PARAM_SET(apm::PARAM_SET_DATA {
            param_value: v,
            target_system: 1,
            target_component: 191,
            param_id: "AVO_HOVER_TOL".into(),
            param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    };
    let value_of_hover_tol = |h: &MavHeader, m: &MavMessage| match m {
        MavMessage::PARAM_VALUE(p)
            if h.component_id == 191 && text(&p.param_id) == "AVO_HOVER_TOL" =>
        {
            Some(p.param_value)
        }
        _ => None,
    };
    gcs_send(gcs, mock_addr, 255, &set(0.1)).await;
    let (v, _) = gcs_recv(gcs, 3.0, value_of_hover_tol).await;
    assert!((v - 0.1).abs() < 1e-6);
    assert_eq!(r.link.params().get("AVO_HOVER_TOL"), Some(0.1));
    // Out of range: the unchanged value comes back.
    gcs_send(gcs, mock_addr, 255, &set(9.0)).await;
    let (v, _) = gcs_recv(gcs, 3.0, value_of_hover_tol).await;
    assert!((v - 0.1).abs() < 1e-6);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn long_status_text_is_chunked_and_everything_is_in_the_tlog() {
    let port = free_port();
    let (_mock, s) = spawn_mock(Flavour::ArduPilot, port, false, true).await;
    let s = s.unwrap();
    let dir = std::env::temp_dir().join(format!("avoharvest-link-tlog-{}", std::process::id()));
    let path = dir.join("run.tlog");
    let tlog = TlogWriter::create(&path).unwrap();
    let link = link::start(
        system_clock(),
        &link_cfg(port),
        Params::defaults(),
        Some(tlog),
        None,
    )
    .await
    .unwrap();
    wait_until(5.0, || link.status().link_up).await;
    link.named_float("hv_drift", 0.021).unwrap();
    let (v, _) = gcs_recv(&s, 3.0, |h, m| match m {
        MavMessage::NAMED_VALUE_FLOAT(n) if h.component_id == 191 => Some((text(&n.name), n.value)),
        _ => None,
    })
    .await;
    assert_eq!(v, ("hv_drift".to_string(), 0.021));
    let long = "AvoHarvest: this message is longer than fifty bytes and must arrive in two chunks";
    link.status_text(apm::MavSeverity::MAV_SEVERITY_INFO, long)
        .unwrap();
    let mut chunks = Vec::new();
    while chunks.len() < 2 {
        let (c, _) = gcs_recv(&s, 3.0, |h, m| match m {
            MavMessage::STATUSTEXT(t) if h.component_id == 191 => {
                Some((t.id, t.chunk_seq, text(&t.text)))
            }
            _ => None,
        })
        .await;
        chunks.push(c);
    }
    assert!(chunks[0].0 != 0 && chunks[0].0 == chunks[1].0);
    assert_eq!((chunks[0].1, chunks[1].1), (0, 1));
    assert_eq!(format!("{}{}", chunks[0].2, chunks[1].2), long);
    // Link up means the autopilot's heartbeat was logged; ours goes out on the first tick.
    link.shutdown().await;
    let conn = mavlink::connect::<MavMessage>(&format!("file:{}", path.display())).unwrap();
    let (mut ours, mut theirs) = (0, 0);
    while let Ok((h, m)) = mavlink::MavConnection::recv(&conn) {
        if let MavMessage::HEARTBEAT(_) = m {
            if h.component_id == 191 {
                ours += 1;
            } else if h.component_id == 1 {
                theirs += 1;
            }
        }
    }
    assert!(
        ours >= 1 && theirs >= 1,
        "tlog heartbeats: ours {ours}, autopilot {theirs}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tcp_link_waits_for_the_autopilot_and_reconnects_after_a_drop() {
    let port = free_port();
    // The companion starts first: it keeps trying until the autopilot is up.
    let link = link::start(
        system_clock(),
        &link_cfg(port),
        Params::defaults(),
        None,
        None,
    )
    .await
    .unwrap();
    let mut ev = link.events();
    sleep(Duration::from_millis(700)).await;
    assert!(!link.status().link_up);
    let addr = format!("tcpin:127.0.0.1:{port}");
    let first = autopilot::spawn(AutopilotConfig::new(
        Flavour::ArduPilot,
        addr.parse().unwrap(),
    ))
    .await
    .unwrap();
    next_event(&mut ev, 5.0, |e| matches!(e, Event::Connected { .. })).await;
    // The autopilot goes away (its TCP server and connection close) and comes back.
    first.shutdown();
    next_event(&mut ev, 4.0, |e| *e == Event::Stopped(StopReason::LinkLost)).await;
    sleep(Duration::from_millis(200)).await;
    let _second = autopilot::spawn(AutopilotConfig::new(
        Flavour::ArduPilot,
        addr.parse().unwrap(),
    ))
    .await
    .unwrap();
    next_event(&mut ev, 5.0, |e| matches!(e, Event::Connected { .. })).await;
    assert!(link.status().link_up);
    assert_eq!(link.status().link_losses, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_signing_required_only_signed_commands_are_obeyed() {
    let dir = std::env::temp_dir().join(format!("avoharvest-signing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let key_file = dir.join("key.hex");
    std::fs::write(&key_file, "11".repeat(32) + "\n").unwrap();
    let kf = key_file.display().to_string();
    let r = rig_with(Flavour::ArduPilot, false, true, None, |c| {
        c.signing = Some(avoharvest::config::SigningSettings {
            key_file: kf,
            require_signed_commands: true,
        })
    })
    .await;
    let gcs = r.gcs.as_ref().unwrap();
    // The companion signs what it sends.
    let mut buf = vec![0u8; 2048];
    let (mock_addr, signed) = timeout(Duration::from_secs(3), async {
        loop {
            let (n, from) = gcs.recv_from(&mut buf).await.unwrap();
            if let Ok((h, MavMessage::HEARTBEAT(_))) = decode(&buf[..n]) {
                if h.component_id == 191 {
                    return (from, avoharvest::link::codec::is_signed(&buf[..n]));
                }
            }
        }
    })
    .await
    .unwrap();
    assert!(signed);
    // Unsigned: refused.
    assert_eq!(
        gcs_command(gcs, mock_addr, 255, MavCmd::MAV_CMD_USER_2, 0.0, 0.0).await,
        MavResult::MAV_RESULT_DENIED
    );
    // Signed with the shared key: obeyed.
    let sd =
        mavlink::SigningData::from_config(mavlink::SigningConfig::new([0x11; 32], 1, true, false));
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 1,
    };
    let frame = avoharvest::link::codec::encode_signed(
        h,
        &command(MavCmd::MAV_CMD_USER_2, 0.0, 0.0),
        Some(&sd),
    );
    gcs.send_to(&frame, mock_addr).await.unwrap();
    let (res, _) = gcs_recv(gcs, 3.0, ack_for(MavCmd::MAV_CMD_USER_2)).await;
    assert_eq!(res, MavResult::MAV_RESULT_ACCEPTED);
    let stops = r.link.safety().stops;
    // Signed with another key: dropped by the companion, no answer, no effect.
    let wrong =
        mavlink::SigningData::from_config(mavlink::SigningConfig::new([0x22; 32], 1, true, false));
    let frame = avoharvest::link::codec::encode_signed(
        h,
        &command(MavCmd::MAV_CMD_USER_2, 0.0, 0.0),
        Some(&wrong),
    );
    let rejected = r.link.status().rejected_frames;
    gcs.send_to(&frame, mock_addr).await.unwrap();
    wait_until(3.0, || r.link.status().rejected_frames > rejected).await;
    assert_eq!(r.link.safety().stops, stops);
    // An unsigned PARAM_SET changes nothing: the current value comes back.
    let set = MavMessage::PARAM_SET(apm::PARAM_SET_DATA {
        param_value: 0.3,
        target_system: 1,
        target_component: 191,
        param_id: "AVO_HOVER_TOL".into(),
        param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    gcs_send(gcs, mock_addr, 255, &set).await;
    let (v, _) = gcs_recv(gcs, 3.0, |h, m| match m {
        MavMessage::PARAM_VALUE(p) if h.component_id == 191 => Some(p.param_value),
        _ => None,
    })
    .await;
    assert!((v - 0.05).abs() < 1e-6, "{v}");
    assert_eq!(r.link.param("AVO_HOVER_TOL"), 0.05f32 as f64);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_malformed_signing_key_is_refused_with_the_file_name() {
    let dir = std::env::temp_dir().join(format!("avoharvest-badkey-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("key.hex");
    std::fs::write(&f, "not a key").unwrap();
    let e = load_signing_key(&f.display().to_string())
        .unwrap_err()
        .to_string();
    assert!(e.contains("key.hex") && e.contains("64 hex digits"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn links_over_udp_too() {
    let port = free_port();
    let mock = autopilot::spawn(AutopilotConfig::new(
        Flavour::ArduPilot,
        format!("udpin:127.0.0.1:{port}").parse().unwrap(),
    ))
    .await
    .unwrap();
    let mut c = link_cfg(port);
    c.fc = format!("udpout:127.0.0.1:{port}");
    let link = link::start(system_clock(), &c, Params::defaults(), None, None)
        .await
        .unwrap();
    wait_until(5.0, || link.status().link_up).await;
    wait_until(8.0, || mock.state().stream_hz.len() == 5).await;
}

/// Asserts that the mock receives no setpoint over one second, allowing 300 ms for frames
/// already on the wire (a measurement window, not synchronisation).
async fn no_setpoints_reach_the_mock(r: &Rig, after: &str) {
    sleep(Duration::from_millis(300)).await;
    let n = r.mock.state().setpoints;
    sleep(Duration::from_millis(1000)).await;
    assert_eq!(
        r.mock.state().setpoints,
        n,
        "setpoints reached the mock {after}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn operator_abort_in_control_stops_setpoints_at_the_mock() {
    let r = rig(Flavour::ArduPilot, false, true, None).await;
    let gcs = r.gcs.as_ref().unwrap();
    let (_, mock_addr) = gcs_recv(gcs, 3.0, |h, _| (h.component_id == 1).then_some(())).await;
    airborne_in_control(&r).await;
    let before = r.mock.state().setpoints;
    sleep(Duration::from_millis(300)).await;
    assert!(
        r.mock.state().setpoints > before,
        "not streaming before the abort"
    );
    assert_eq!(
        gcs_command(gcs, mock_addr, 255, MavCmd::MAV_CMD_USER_2, 0.0, 0.0).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    no_setpoints_reach_the_mock(&r, "after the operator's abort").await;
    let s = r.link.safety();
    assert!(s.must_stow());
    assert_eq!(s.last_stop.unwrap().reason, StopReason::Abort);
    // ArduPilot holds the last setpoint in GUIDED: the vehicle stays put.
    assert!(r.mock.state().vel.norm() < 0.5);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn low_battery_stops_setpoints_at_the_mock_and_control_stays_refused_while_low() {
    let r = rig(Flavour::ArduPilot, false, false, None).await;
    airborne_in_control(&r).await;
    r.mock.set_battery(20.0);
    let mut safety = r.link.watch_safety();
    timeout(
        Duration::from_secs(3),
        safety.wait_for(|s| s.battery_low && !s.in_control),
    )
    .await
    .expect("low battery seen")
    .unwrap();
    no_setpoints_reach_the_mock(&r, "after low battery").await;
    let here = r.link.latest_position().unwrap().ned_m;
    let e = r.link.take_control(here, 0.0).await.unwrap_err();
    assert!(
        matches!(e, avoharvest::link::LinkError::Refused(_)),
        "{e:?}"
    );
    no_setpoints_reach_the_mock(&r, "after a refused take_control").await;
    // A fresh battery (the mock's swap): control may be taken again.
    r.mock.set_battery(90.0);
    timeout(Duration::from_secs(3), safety.wait_for(|s| !s.battery_low))
        .await
        .expect("battery recovery seen")
        .unwrap();
    r.link.take_control(here, 0.0).await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_pilot_mode_change_stops_setpoints_at_the_mock() {
    let r = rig_with(Flavour::Px4, false, false, None, |_| {}).await;
    airborne_in_control(&r).await;
    wait_until(2.0, || Flavour::Px4.is_offboard(r.mock.state().custom_mode)).await;
    // Back to the mode it was in before our switch, before the companion has seen a
    // heartbeat in OFFBOARD: the accepted switch is what tells it the vehicle was offboard.
    r.mock.pilot_mode(Flavour::Px4.hold_mode());
    let mut safety = r.link.watch_safety();
    timeout(Duration::from_secs(3), safety.wait_for(|s| !s.in_control))
        .await
        .expect("takeover seen")
        .unwrap();
    assert!(matches!(
        r.link.safety().last_stop.unwrap().reason,
        StopReason::PilotTakeover { .. }
    ));
    no_setpoints_reach_the_mock(&r, "after the PX4 pilot's mode change").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_safety_reader_still_sees_every_stop() {
    let r = rig(Flavour::ArduPilot, false, true, None).await;
    let gcs = r.gcs.as_ref().unwrap();
    let (_, mock_addr) = gcs_recv(gcs, 3.0, |h, _| (h.component_id == 1).then_some(())).await;
    // A reader busy elsewhere (planning, say): it takes its receivers and does not look.
    let mut slow = r.link.watch_safety();
    let seen = slow.borrow_and_update().stops;
    let mut events = r.link.events();
    airborne_in_control(&r).await;
    // Abort, take control again, then the pilot takes over: two stops while it is busy,
    // and far more than the event queue holds in between.
    assert_eq!(
        gcs_command(gcs, mock_addr, 255, MavCmd::MAV_CMD_USER_2, 0.0, 0.0).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    let p = r.link.latest_position().unwrap().ned_m;
    r.link.take_control(p, 0.0).await.unwrap();
    for i in 0..100 {
        r.link.named_int("spam", i).unwrap();
    }
    r.mock.pilot_mode(Flavour::ArduPilot.hold_mode());
    wait_until(3.0, || !r.link.safety().in_control).await;
    // The watch never lags: the latest value, and the count says two stops were missed.
    assert!(slow.has_changed().unwrap());
    let s = slow.borrow_and_update().clone();
    assert_eq!(s.stops, seen + 2);
    assert!(s.stopped_since(seen) && s.must_stow());
    assert!(matches!(
        s.last_stop.unwrap().reason,
        StopReason::PilotTakeover { .. }
    ));
    // The display events are all there too in this case, but they are not what safety reads.
    let mut kinds = Vec::new();
    while let Ok(e) = events.try_recv() {
        kinds.push(e);
    }
    assert!(
        kinds.contains(&Event::Stopped(StopReason::Abort)),
        "{kinds:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parameter_sets_from_outside_the_allow_list_change_nothing_and_are_not_saved() {
    let dir = std::env::temp_dir().join(format!("avoharvest-allow-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("params.yaml");
    let port = free_port();
    let (_mock, s) = spawn_mock(Flavour::ArduPilot, port, false, true).await;
    let s = s.unwrap();
    let link = link::start(
        system_clock(),
        &link_cfg(port),
        Params::load(&file).unwrap(),
        None,
        None,
    )
    .await
    .unwrap();
    wait_until(5.0, || link.status().link_up).await;
    let (_, mock_addr) = gcs_recv(&s, 3.0, |h, _| (h.component_id == 1).then_some(())).await;
    let set = MavMessage::PARAM_SET(apm::PARAM_SET_DATA {
        param_value: 4.5,
        target_system: 1,
        target_component: 191,
        param_id: "AVO_STEP_MAX".into(),
        param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    let value = |h: &MavHeader, m: &MavMessage| match m {
        MavMessage::PARAM_VALUE(p)
            if h.component_id == 191 && text(&p.param_id) == "AVO_STEP_MAX" =>
        {
            Some(p.param_value)
        }
        _ => None,
    };
    // System 77 is not in link.gcs_system_ids: answered with the current value, not applied.
    gcs_send(&s, mock_addr, 77, &set).await;
    assert_eq!(gcs_recv(&s, 3.0, value).await.0, 1.0);
    assert_eq!(link.param("AVO_STEP_MAX"), 1.0);
    // The ground station may; the value is saved (off the link task) and survives a restart.
    gcs_send(&s, mock_addr, 255, &set).await;
    assert_eq!(gcs_recv(&s, 3.0, value).await.0, 4.5);
    link.shutdown().await;
    assert_eq!(Params::load(&file).unwrap().get("AVO_STEP_MAX"), Some(4.5));
    std::fs::remove_dir_all(&dir).ok();
}
