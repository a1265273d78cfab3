//! `cargo bench -p backend-can`: codec throughput and the host cost of a
//! 6-axis CSP cycle on the in-process bus. Prints:
//!
//! - `can.codec.frames_per_s`: encode plus decode of a mix of frames (SDO,
//!   RPDO, TPDO, heartbeat, EMCY, MIT command and reply), best of 5 windows.
//! - `can.cycle_overhead_us`: one CSP cycle through the real stack: the
//!   master sends SYNC and 6 RPDO1s through its port; 6 emulated drives
//!   (tokio tasks, the same runner as in the tests) receive them and answer
//!   with TPDO1; the master's receive task decodes all 6 and the cycle
//!   waits until it has. Everything runs on one thread (a current-thread
//!   runtime), so the figure is the whole host's work per cycle, drive
//!   emulation included. Best of 5 windows.
//! - `can.max_cycle_hz_inproc`: such cycles back to back for a 2 s window.

use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

use backend_can::canopen::{
    Emcy, NmtCommand, NmtState, SdoAddr, SdoClient, cob, configure_pdo, heartbeat_frame,
    parse_heartbeat,
};
use backend_can::emulator::{Cia402Drive, DriveConfig, spawn_drive};
use backend_can::master::{
    CanOpenMaster, MasterTiming, decode_tpdo1, rpdo1_frame, rpdo1_map, tpdo1_map,
};
use backend_can::mit::{self, MitCommand, MitFamily, MitModel, MitReply};
use backend_can::{CanFrame, VirtualBus};

const WINDOWS: usize = 5;

fn codec_frames_per_s() -> f64 {
    let lim = MitModel::Dm4310.limits();
    let tx = tpdo1_map();
    let rx = rpdo1_map();
    let reply = CanFrame::new(0x581, &[0x60, 0x40, 0x60, 0x00, 0, 0, 0, 0])
        .unwrap_or(CanFrame::eight(0, [0; 8]));
    let mut best = 0.0f64;
    for _ in 0..WINDOWS {
        let start = Instant::now();
        let mut frames = 0u64;
        let mut sink = 0i64;
        while start.elapsed() < Duration::from_millis(300) {
            for k in 0..1000i32 {
                // RPDO1 out and back.
                let f = rpdo1_frame(3, k, 0x0F);
                let mut out = [0i64; 2];
                rx.unpack(black_box(&f).data(), &[true, false], &mut out);
                sink += out[0];
                // TPDO1.
                let (d, n) = tx.pack(&[0x0627, i64::from(k)]);
                let f = CanFrame::from_parts(0x183, n, d);
                if let Some((sw, p)) = decode_tpdo1(black_box(&f).data()) {
                    sink += i64::from(sw) + i64::from(p);
                }
                // SDO download request and its confirmation.
                let (mut c, req) = SdoClient::download(1, SdoAddr::new(0x6040, 0), &[0x0F, 0x00]);
                black_box(req);
                sink += i64::from(c.on_frame(black_box(&reply)).is_ok());
                // Heartbeat and EMCY.
                let hb = heartbeat_frame(5, NmtState::Operational);
                sink += i64::from(parse_heartbeat(black_box(&hb)).is_some());
                let e = Emcy {
                    code: 0x8611,
                    register: 1,
                    vendor: [0; 5],
                }
                .frame(5);
                sink += Emcy::decode(black_box(&e).data()).map_or(0, |e| i64::from(e.code));
                // MIT command and reply.
                let cmd = MitCommand {
                    position: f64::from(k) * 1e-3,
                    velocity: 0.1,
                    kp: 20.0,
                    kd: 1.0,
                    torque: 0.0,
                };
                let bytes = mit::pack_command(black_box(&cmd), &lim);
                sink += mit::unpack_command(black_box(&bytes), &lim).map_or(0, |c| c.kp as i64);
                let r = MitReply {
                    id: 1,
                    position: cmd.position,
                    velocity: 0.0,
                    torque: 0.1,
                    error: 1,
                    temp_mos: 40,
                    temp_rotor: Some(35),
                };
                let b = mit::encode_reply(&r, MitFamily::Damiao, &lim);
                sink += mit::decode_reply(black_box(&b), MitFamily::Damiao, &lim)
                    .map_or(0, |r| i64::from(r.id));
                frames += 7;
            }
        }
        black_box(sink);
        best = best.max(frames as f64 / start.elapsed().as_secs_f64());
    }
    best
}

/// Six CSP drives and a master on an in-process bus, brought up over SDO.
async fn csp_rig() -> (CanOpenMaster, Vec<backend_can::emulator::DriveHandle>) {
    let bus = VirtualBus::new("bench");
    let drives: Vec<_> = (1..=6u8)
        .map(|n| {
            let d = Cia402Drive::new(DriveConfig::new(n));
            // A long tick: the drives wake for frames, not for a clock.
            spawn_drive(Arc::new(bus.endpoint()), d, Duration::from_secs(3600))
        })
        .collect();
    let nodes: Vec<(u8, String)> = (1..=6u8).map(|n| (n, format!("node {n}"))).collect();
    let timing = MasterTiming {
        sdo_timeout: Duration::from_secs(1),
        heartbeat_timeout: Duration::from_secs(3600),
    };
    let m = CanOpenMaster::start(Arc::new(bus.endpoint()), &nodes, timing);
    for n in 1..=6u8 {
        let id = u16::from(n);
        let writes = configure_pdo(true, 0, cob::RPDO[0] + id, &rpdo1_map(), 1)
            .into_iter()
            .chain(configure_pdo(false, 0, cob::TPDO[0] + id, &tpdo1_map(), 1))
            .chain([(SdoAddr::new(0x6060, 0), vec![8u8])])
            .chain(
                [0x06u16, 0x07, 0x0F].map(|c| (SdoAddr::new(0x6040, 0), c.to_le_bytes().to_vec())),
            );
        for (a, d) in writes {
            if let Err(e) = m.sdo_download(n, a, &d).await {
                panic!("bench bring-up: {e}");
            }
        }
    }
    if let Err(e) = m.nmt(NmtCommand::Start, 0).await {
        panic!("bench bring-up: {e}");
    }
    (m, drives)
}

/// One cycle: SYNC, 6 RPDO1 out, wait until 6 TPDO1 are in and decoded.
async fn cycle(m: &CanOpenMaster, k: i32) -> bool {
    let before: u64 = m.view().nodes.values().map(|n| n.tpdo_count).sum();
    let _ = m.sync().await;
    for n in 1..=6u8 {
        let _ = m.send(rpdo1_frame(n, k, 0x0F)).await;
    }
    m.wait_until(Duration::from_secs(1), |v| {
        (v.nodes.values().map(|n| n.tpdo_count).sum::<u64>() >= before + 6).then_some(())
    })
    .await
    .is_some()
}

fn main() {
    println!(
        "can.codec.frames_per_s: {:.0} frames/s",
        codec_frames_per_s()
    );

    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => panic!("tokio runtime: {e}"),
    };
    let (best_us, hz) = rt.block_on(async {
        let (m, _drives) = csp_rig().await;
        for k in 0..2000 {
            assert!(cycle(&m, k).await, "a drive did not answer");
        }
        let mut best = f64::INFINITY;
        for _ in 0..WINDOWS {
            let n = 20_000;
            let start = Instant::now();
            for k in 0..n {
                assert!(cycle(&m, k % 1000).await, "a drive did not answer");
            }
            best = best.min(start.elapsed().as_secs_f64() * 1e6 / f64::from(n));
        }
        let start = Instant::now();
        let mut cycles = 0u64;
        while start.elapsed() < Duration::from_secs(2) {
            assert!(
                cycle(&m, (cycles % 1000) as i32).await,
                "a drive did not answer"
            );
            cycles += 1;
        }
        (best, cycles as f64 / start.elapsed().as_secs_f64())
    });
    println!("can.cycle_overhead_us: {best_us:.1} us");
    println!("can.max_cycle_hz_inproc: {hz:.0} Hz");
}
