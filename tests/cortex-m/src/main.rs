//! The golden hashes of core's native runtime, bare-metal on an emulated Cortex-M7.
//!
//! Runs [`sutureformer_golden::run`] (the procedure behind `tests/golden/native-hash.txt`:
//! streamed pushes, `encode`, the policy batch and the rollout) on every golden folder with
//! core built without features (no allocator), and prints one `<folder> <hash>` line per
//! folder in the format of `native-hash.txt`, followed by `#` lines of measurements:
//! buffer sizes, the stack's high-water mark (painted stack) and instruction counts
//! (QEMU's `-icount shift=0`: one instruction per nanosecond of virtual time, read from the
//! board's 25 MHz CMSDK timer). Exits (semihosting) with success only when every hash
//! equals the committed one.
//!
//! `cargo run --release` in this folder builds and runs it under
//! `qemu-system-arm -M mps2-an500`; `tests/cortex-m/run` also checks the printed hashes
//! against the file and reports flash and RAM from the ELF's sections.

#![no_std]
#![no_main]

#[cfg(bench_bundle)]
mod bench;

use core::ptr::{addr_of, addr_of_mut};

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use sutureformer_cortex_m::clock::{self, Clock};
use sutureformer_cortex_m::stack;
use sutureformer_golden::run::{self, B, Bundle, T, Timings};

/// `kinematic.safetensors` of a folder whose [`sutureformer_golden::golden_folders!`]
/// entry says `kinematic`, in the `.golden` section too; nothing for the others.
macro_rules! harness_kinematic {
    ($name:literal extrapolator) => {
        &[]
    };
    ($name:literal kinematic) => {{
        #[unsafe(link_section = ".golden")]
        static KINEMATIC: [u8; include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../golden/",
            $name,
            "/kinematic.safetensors"
        ))
        .len()] = *include_bytes!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../golden/",
            $name,
            "/kinematic.safetensors"
        ));
        &KINEMATIC
    }};
}

/// The golden folders with their files in the `.golden` section (PSRAM, see `memory.x`),
/// from the shared list [`sutureformer_golden::golden_folders!`].
macro_rules! harness_bundles {
    ($($name:literal $guide:ident),* $(,)?) => {
        [$({
            #[unsafe(link_section = ".golden")]
            static WEIGHTS: [u8; include_bytes!(concat!(
                env!("CARGO_MANIFEST_DIR"), "/../golden/", $name, "/weights.safetensors"
            ))
            .len()] = *include_bytes!(concat!(
                env!("CARGO_MANIFEST_DIR"), "/../golden/", $name, "/weights.safetensors"
            ));
            #[unsafe(link_section = ".golden")]
            static INPUTS: [u8; include_bytes!(concat!(
                env!("CARGO_MANIFEST_DIR"), "/../golden/", $name, "/inputs.safetensors"
            ))
            .len()] = *include_bytes!(concat!(
                env!("CARGO_MANIFEST_DIR"), "/../golden/", $name, "/inputs.safetensors"
            ));
            Bundle::new(
                $name,
                include_str!(concat!(
                    env!("CARGO_MANIFEST_DIR"), "/../golden/", $name, "/model.json"
                )),
                &WEIGHTS,
                &INPUTS,
                &[],
            )
            .with_kinematic(harness_kinematic!($name $guide))
        }),*]
    };
}

static BUNDLES: [Bundle; run::FOLDERS] = sutureformer_golden::golden_folders!(harness_bundles);

unsafe extern "C" {
    /// Start of the work arena in PSRAM (`memory.x`).
    static mut __sarena: u64;
    /// End of PSRAM (`memory.x`).
    static __earena: u64;
}

/// The work arena: all of PSRAM after the golden files.
fn arena() -> &'static mut [f32] {
    let start = addr_of_mut!(__sarena) as usize;
    let end = addr_of!(__earena) as usize;
    // SAFETY: `memory.x` reserves [__sarena, __earena) (8-aligned, NOLOAD) for this one
    // slice, created once.
    unsafe { core::slice::from_raw_parts_mut(start as *mut f32, (end - start) / 4) }
}

fn mean(v: &[u64]) -> u64 {
    v.iter().sum::<u64>() / (v.len().max(1) as u64)
}

/// Prints the measurements of one folder.
fn report(b: &Bundle, sizes: &run::Sizes, t: &Timings, stack: usize) {
    let name = b.name;
    let kib = |f32s: usize| f32s as f64 * 4.0 / 1024.0;
    hprintln!(
        "# {}: weights {} B; buffers (f32): frame {}, scratch_len(T={}) {}, stream_len(T={}) {} = {:.1} KiB; all work {:.1} KiB; stack peak {} B",
        name,
        b.weights().len(),
        sizes.frame,
        T,
        sizes.scratch,
        T,
        sizes.stream,
        kib(sizes.scratch + sizes.stream + sizes.frame),
        kib(sizes.total),
        stack
    );
    let pushes = &t.push[..T];
    if pushes.iter().all(|&p| p == 0) {
        hprintln!(
            "# {}: instructions: no streamed push (window guidance does not stream)",
            name
        );
    } else {
        hprintln!(
            "# {}: instructions: streamed push (sample 0, frames 1..{}) {:?}, mean {}",
            name,
            T,
            pushes,
            mean(pushes)
        );
    }
    for s in 0..B {
        hprintln!(
            "# {}: instructions: sample {}: encode of its observation {}, rollout {}, full prediction (encode + rollout) {}",
            name,
            s,
            t.encode[s],
            t.rollout[s],
            t.encode[s] + t.rollout[s]
        );
    }
    hprintln!(
        "# {}: instructions: policy batch of {} steps {}",
        name,
        run::P,
        t.policy_batch
    );
}

/// Prints what [`bench::bench`] measured.
#[cfg(bench_bundle)]
fn report_bench(r: &bench::Report, stack: usize) {
    let kib = |f32s: usize| f32s as f64 * 4.0 / 1024.0;
    hprintln!(
        "# bench: guidance {} (model.json); kinematic.safetensors {} B",
        r.guide,
        r.kinematic
    );
    hprintln!(
        "# bench: weights {} B; RAM buffers (f32): stream_len({}) {} + frame {} + step_scratch_len {} = {:.1} KiB; stack peak {} B",
        r.weights,
        bench::FRAMES,
        r.stream,
        r.frame,
        r.step,
        kib(r.stream + r.frame + r.step),
        stack
    );
    let n = bench::FRAMES;
    let total: u64 = r.push.iter().sum();
    hprintln!(
        "# bench: instructions per streamed push: frame 1 {}, frame {} {}, frame {} {}, mean {}",
        r.push[0],
        n / 4,
        r.push[n / 4 - 1],
        n,
        r.push[n - 1],
        mean(&r.push)
    );
    hprintln!(
        "# bench: instructions: rollout of {} steps {}; full prediction ({} pushes + rollout) {}; live update (push of frame {} + rollout) {}",
        bench::N_PRED,
        r.rollout,
        n,
        total + r.rollout,
        n,
        r.push[n - 1] + r.rollout
    );
    let mut conv_total = 0;
    for (i, l) in r.layers[..r.n_convs].iter().enumerate() {
        conv_total += l.instructions;
        hprintln!(
            "# bench: conv {}: {} -> {} channels, stride {}, input {}x{}: {} MAC, {} instructions ({:.2} per MAC)",
            i,
            l.c_in,
            l.c_out,
            l.stride,
            l.input,
            l.input,
            l.macs,
            l.instructions,
            l.instructions as f64 / l.macs as f64
        );
    }
    hprintln!("# bench: convolutions alone {} instructions", conv_total);
}

#[entry]
fn main() -> ! {
    let mut clock = Clock::start();
    let n = 1_000_000;
    hprintln!(
        "# clock: a loop of {} instructions counts {}",
        2 * n,
        clock::calibrate(&mut clock, n)
    );
    let work = arena();
    hprintln!("# arena: {} KiB of PSRAM", work.len() * 4 / 1024);
    let mut failed = 0;
    for b in &BUNDLES {
        let sizes = match run::sizes(b) {
            Ok(s) => s,
            Err(e) => {
                hprintln!("error {}", e);
                failed += 1;
                continue;
            }
        };
        if sizes.total > work.len() {
            hprintln!(
                "skip {} (needs {} KiB of work memory, the arena has {} KiB)",
                b.name,
                sizes.total * 4 / 1024,
                work.len() * 4 / 1024
            );
            continue;
        }
        let work = &mut work[..sizes.total];
        work.fill(0.0);
        stack::paint();
        let result = run::run(b, work, &mut || clock.instructions());
        let stack = stack::high_water();
        match result {
            Ok((outputs, timings)) => {
                let h = outputs.hash();
                let ok = run::committed_hash(b.name) == Some(h);
                hprintln!("{} {:016x}", b.name, h);
                if !ok {
                    hprintln!("# {}: differs from tests/golden/native-hash.txt", b.name);
                    failed += 1;
                }
                report(b, &sizes, &timings, stack);
            }
            Err(e) => {
                hprintln!("error {}", e);
                failed += 1;
            }
        }
    }
    #[cfg(bench_bundle)]
    {
        work.fill(0.0);
        stack::paint();
        let result = bench::bench(work, &mut || clock.instructions());
        let stack = stack::high_water();
        match result {
            Ok(r) => report_bench(&r, stack),
            Err(e) => {
                hprintln!("error {}", e);
                failed += 1;
            }
        }
    }
    if failed == 0 {
        hprintln!("# all hashes equal the committed ones");
        debug::exit(debug::EXIT_SUCCESS);
    } else {
        hprintln!("# {} folder(s) failed", failed);
        debug::exit(debug::EXIT_FAILURE);
    }
    halt()
}

/// Where execution ends if the semihosting exit returns (no debugger attached).
fn halt() -> ! {
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    hprintln!("error panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    halt()
}
