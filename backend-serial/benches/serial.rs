//! Benchmark of the serial backend (`cargo bench -p backend-serial`):
//!
//! - `serial.cycle_us`: one sync write of goal positions plus one sync read
//!   of present positions of 6 STS3215 servos (an SO-101), run as a job on
//!   the arm's bus thread from async code, through a pty to the emulator;
//! - `serial.driver_overhead_us`: the host time of that cycle spent in the
//!   driver (async hand-off, encoding, decoding, syscalls), that is the cycle
//!   time minus the time blocked waiting for replies on the port;
//! - `serial.codec.packets_per_s`: packets encoded and decoded per second by
//!   the sans-I/O codecs (Dynamixel and Feetech status packets, alternating).
//!
//! Each figure is the best of several windows: this runs on small shared
//! VMs where a window can be slowed by other work.

use std::hint::black_box;
use std::time::{Duration, Instant};

use backend_serial::emulator::{Emulator, EmulatorConfig};
use backend_serial::feetech::{self, Endian, sts3215};
use backend_serial::{BusConfig, BusHandle, Protocol, ServoBus, dynamixel};

const WINDOWS: usize = 7;
const CYCLES: usize = 400;

fn main() {
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("bench: no tokio runtime: {e}");
            std::process::exit(1);
        }
    };
    let (cycle, overhead) = match rt.block_on(cycle_bench()) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("bench: {e}");
            std::process::exit(1);
        }
    };
    println!("serial.cycle_us: {cycle:.0} us");
    println!("serial.driver_overhead_us: {overhead:.1} us");
    println!("serial.codec.packets_per_s: {:.0} packets/s", codec_bench());
}

async fn cycle_bench() -> Result<(f64, f64), String> {
    let ids = [1u8, 2, 3, 4, 5, 6];
    let protocol = Protocol::Feetech(Endian::Little);
    let emu = Emulator::spawn(EmulatorConfig::new(protocol, sts3215::MODEL, &ids))
        .map_err(|e| format!("emulator: {e}"))?;
    let transport = emu.open_transport().map_err(|e| format!("pty: {e}"))?;
    let bus = ServoBus::new(
        Box::new(transport),
        protocol,
        BusConfig {
            timeout: Duration::from_millis(50),
            retries: 2,
        },
    );
    let handle = BusHandle::spawn(bus).map_err(|e| e.to_string())?;
    let cycle = |k: usize| {
        let handle = handle.clone();
        async move {
            handle
                .run(move |b| {
                    let goals: Vec<(u8, i64)> = ids
                        .iter()
                        .map(|&id| (id, 2048 + (k % 64) as i64 + i64::from(id)))
                        .collect();
                    b.sync_write_values(sts3215::GOAL_POSITION, &goals)?;
                    let present = b.sync_read(&ids, sts3215::PRESENT_POSITION)?;
                    Ok::<_, backend_serial::BusError>((present, b.stats().port_wait))
                })
                .await
                .map_err(|e| e.to_string())?
                .map_err(|e| e.to_string())
        }
    };
    // Warm up.
    for k in 0..100 {
        cycle(k).await?;
    }
    let mut best_cycle = f64::INFINITY;
    let mut best_overhead = f64::INFINITY;
    for w in 0..WINDOWS {
        let (_, wait0) = cycle(w).await?;
        let t0 = Instant::now();
        let mut wait1 = wait0;
        for k in 0..CYCLES {
            let (present, wait) = cycle(k).await?;
            black_box(present);
            wait1 = wait;
        }
        let total = t0.elapsed();
        // The last cycle's port wait is included in `wait1`, its own time in
        // `total`; the first read of `wait0` came before the window.
        let waited = wait1.saturating_sub(wait0);
        let per = total.as_secs_f64() * 1e6 / CYCLES as f64;
        let overhead = total.saturating_sub(waited).as_secs_f64() * 1e6 / CYCLES as f64;
        best_cycle = best_cycle.min(per);
        best_overhead = best_overhead.min(overhead);
    }
    handle.shutdown().await;
    // The figures are real only if every instruction crossed the pty and
    // every servo answered each sync read.
    let cycles = (100 + WINDOWS * (CYCLES + 1)) as u64;
    let stats = emu.stats();
    if stats.instructions != 2 * cycles || stats.replies != ids.len() as u64 * cycles {
        return Err(format!(
            "the emulator saw {} instructions and sent {} replies; expected {} and {}",
            stats.instructions,
            stats.replies,
            2 * cycles,
            ids.len() as u64 * cycles
        ));
    }
    Ok((best_cycle, best_overhead))
}

fn codec_bench() -> f64 {
    let data = 2048i32.to_le_bytes();
    let mut best = 0.0_f64;
    let mut out = Vec::with_capacity(64);
    let mut dxl = dynamixel::Decoder::new();
    let mut fee = feetech::Decoder::new();
    for _ in 0..WINDOWS {
        let n = 200_000;
        let t0 = Instant::now();
        let mut decoded = 0usize;
        for i in 0..n {
            out.clear();
            let id = (i % 6) as u8 + 1;
            if i % 2 == 0 {
                dynamixel::status(id, 0, &data, &mut out);
                dxl.push(&out);
                if let Some(Ok(p)) = dxl.next_packet() {
                    decoded += p.params.len();
                }
            } else {
                feetech::status(id, 0, &data[..2], &mut out);
                fee.push(&out);
                if let Some(Ok(p)) = fee.next_packet() {
                    decoded += p.params.len();
                }
            }
        }
        black_box(decoded);
        best = best.max(n as f64 / t0.elapsed().as_secs_f64());
    }
    best
}
