//! The bus client against the emulator, instruction by instruction, for both
//! protocols: ping, read, write, sync read, sync write, bulk read, reboot.

#![allow(clippy::unwrap_used)]

use std::time::Duration;

use backend_serial::dynamixel::xseries;
use backend_serial::emulator::{Emulator, EmulatorConfig};
use backend_serial::feetech::{Endian, sts3215};
use backend_serial::{BusConfig, BusError, BusHandle, Protocol, ServoBus};

fn bus(emu: &Emulator, protocol: Protocol) -> ServoBus {
    let t = emu.open_transport().unwrap();
    ServoBus::new(
        Box::new(t),
        protocol,
        BusConfig {
            timeout: Duration::from_millis(200),
            retries: 2,
        },
    )
}

#[test]
fn dynamixel_instructions_round_trip_through_the_pty() {
    let emu = Emulator::spawn(EmulatorConfig::new(Protocol::Dynamixel, 1020, &[1, 2, 3])).unwrap();
    let mut b = bus(&emu, Protocol::Dynamixel);
    let info = b.ping(2).unwrap();
    assert_eq!(info.model, Some(1020));
    assert!(matches!(b.ping(9), Err(BusError::Timeout { .. })));
    assert_eq!(b.read_value(1, xseries::PRESENT_POSITION).unwrap(), 2048);
    b.write_value(3, xseries::OPERATING_MODE, 5).unwrap();
    assert_eq!(emu.servo(3).unwrap().mode, 5);
    b.sync_write_values(xseries::PROFILE_VELOCITY, &[(1, 7), (2, 8)])
        .unwrap();
    let v = b.sync_read(&[1, 2], xseries::PROFILE_VELOCITY).unwrap();
    assert_eq!(
        v,
        vec![7u32.to_le_bytes().to_vec(), 8u32.to_le_bytes().to_vec()]
    );
    let bulk = b
        .bulk_read(&[
            (1, xseries::PRESENT_INPUT_VOLTAGE),
            (2, xseries::PRESENT_TEMPERATURE),
        ])
        .unwrap();
    assert_eq!(bulk, vec![120u16.to_le_bytes().to_vec(), vec![35]]);
    // The EEPROM is locked while torque is on: an access error, decoded.
    b.write_value(1, xseries::TORQUE_ENABLE, 1).unwrap();
    let e = b.write_value(1, xseries::OPERATING_MODE, 3).unwrap_err();
    assert!(
        e.to_string().contains("access error") && e.to_string().contains("servo 1"),
        "{e}"
    );
    // Reboot clears a hardware error and turns torque off.
    emu.overload(2);
    b.read(2, xseries::PRESENT_POSITION).unwrap();
    assert_eq!(b.take_hardware_alerts().len(), 1);
    b.reboot(2).unwrap();
    let s = emu.servo(2).unwrap();
    assert_eq!((s.hardware_error, s.torque), (0, false));
    assert!(b.stats().retries >= 2, "the unanswered ping was retried");
}

#[test]
fn feetech_instructions_round_trip_through_the_pty() {
    let p = Protocol::Feetech(Endian::Little);
    let emu = Emulator::spawn(EmulatorConfig::new(p, 777, &[1, 2])).unwrap();
    let mut b = bus(&emu, p);
    assert_eq!(b.ping(1).unwrap().model, None);
    assert_eq!(b.read_value(2, sts3215::MODEL_NUMBER).unwrap(), 777);
    b.write_value(1, sts3215::GOAL_SPEED, 1000).unwrap();
    assert_eq!(emu.servo(1).unwrap().profile_velocity, 1000);
    b.sync_write_values(sts3215::ACCELERATION, &[(1, 10), (2, 20)])
        .unwrap();
    assert_eq!(
        b.sync_read(&[1, 2], sts3215::ACCELERATION).unwrap(),
        vec![vec![10], vec![20]]
    );
    let pos = b.sync_read(&[1, 2], sts3215::PRESENT_POSITION).unwrap();
    assert_eq!(
        pos[0],
        2048u16.to_le_bytes().to_vec(),
        "STS is little-endian"
    );
    assert!(matches!(
        b.bulk_read(&[(1, sts3215::PRESENT_POSITION)]),
        Err(BusError::Unsupported { .. })
    ));
    assert!(matches!(b.reboot(1), Err(BusError::Unsupported { .. })));
}

#[test]
fn scs_servos_answer_big_endian() {
    let p = Protocol::Feetech(Endian::Big);
    let emu = Emulator::spawn(EmulatorConfig::new(p, 5, &[4])).unwrap();
    let mut b = bus(&emu, p);
    let raw = b.read(4, sts3215::PRESENT_POSITION).unwrap();
    assert_eq!(raw, 2048u16.to_be_bytes().to_vec());
    assert_eq!(b.read_value(4, sts3215::PRESENT_POSITION).unwrap(), 2048);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bus_thread_runs_jobs_off_the_runtime_and_closes_on_shutdown() {
    let emu = Emulator::spawn(EmulatorConfig::new(Protocol::Dynamixel, 1020, &[1])).unwrap();
    let handle = BusHandle::spawn(bus(&emu, Protocol::Dynamixel)).unwrap();
    let m = handle.run(|b| b.ping(1)).await.unwrap().unwrap();
    assert_eq!(m.model, Some(1020));
    handle.shutdown().await;
    let e = handle.run(|b| b.ping(1)).await.unwrap_err();
    assert!(matches!(e, BusError::Closed { .. }), "{e}");
}

#[test]
fn a_pty_opened_by_name_works_like_a_real_port() {
    let emu = Emulator::spawn(EmulatorConfig::new(Protocol::Dynamixel, 1020, &[1])).unwrap();
    let t = backend_serial::SerialTransport::open(emu.port_name(), 1_000_000).unwrap();
    let mut b = ServoBus::new(Box::new(t), Protocol::Dynamixel, BusConfig::default());
    assert_eq!(b.ping(1).unwrap().model, Some(1020));
}
