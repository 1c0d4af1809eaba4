//! Measuring on QEMU's `mps2-an500` (Cortex-M7), shared by the harness and the firmware
//! example: an instruction clock and stack painting.

#![no_std]

/// Instructions executed, read from the board's timer under QEMU's `-icount shift=0`.
pub mod clock {
    /// Instructions per tick of the timer: `-icount shift=0` runs one instruction per
    /// virtual nanosecond and the mps2 timers count at 25 MHz.
    pub const INSTRUCTIONS_PER_TICK: u64 = 40;

    /// The CMSDK APB timer 0 of the mps2 boards: `CTRL`, `VALUE` (counts down), `RELOAD`.
    const TIMER0: usize = 0x4000_0000;

    /// A monotonic instruction count from timer 0 (32-bit ticks, extended across wraps:
    /// read it at least once per 171 s of virtual time).
    pub struct Clock {
        last: u32,
        ticks: u64,
    }

    impl Clock {
        /// Starts timer 0 from its top value.
        pub fn start() -> Self {
            let t = TIMER0 as *mut u32;
            // SAFETY: the mps2-an500 maps the CMSDK timer 0 registers at TIMER0; these
            // are plain word writes to RELOAD, VALUE and CTRL (enable).
            unsafe {
                t.add(2).write_volatile(u32::MAX);
                t.add(1).write_volatile(u32::MAX);
                t.write_volatile(1);
            }
            Self {
                last: u32::MAX,
                ticks: 0,
            }
        }

        /// Instructions since [`start`](Self::start) (in steps of
        /// [`INSTRUCTIONS_PER_TICK`]).
        pub fn instructions(&mut self) -> u64 {
            // SAFETY: reads the VALUE register of timer 0 (see `start`).
            let now = unsafe { (TIMER0 as *const u32).add(1).read_volatile() };
            self.ticks += u64::from(self.last.wrapping_sub(now));
            self.last = now;
            self.ticks * INSTRUCTIONS_PER_TICK
        }
    }

    /// Instructions of a loop of `n` `subs`/`bne` pairs (2n instructions) as the clock
    /// sees them: checks the clock's calibration.
    pub fn calibrate(clock: &mut Clock, n: u32) -> u64 {
        let start = clock.instructions();
        // SAFETY: a register-only countdown loop.
        unsafe {
            core::arch::asm!(
                "2:",
                "subs {0}, {0}, #1",
                "bne 2b",
                inout(reg) n.max(1) => _,
                options(nomem, nostack),
            );
        }
        clock.instructions() - start
    }
}

/// The stack's high-water mark: paint the free stack, run, find the deepest word changed.
pub mod stack {
    use core::ptr::addr_of;

    /// What the stack is painted with.
    const PAINT: u32 = 0xC0FF_EE11;

    unsafe extern "C" {
        /// End of the statics in RAM (cortex-m-rt): the lowest address the stack may reach.
        static __sheap: u32;
        /// Top of the stack (cortex-m-rt).
        static _stack_start: u32;
    }

    fn bounds() -> (usize, usize) {
        (addr_of!(__sheap) as usize, addr_of!(_stack_start) as usize)
    }

    /// Paints the free stack, from the statics' end up to just below this call's frame.
    #[inline(never)]
    pub fn paint() {
        let (bottom, _) = bounds();
        let sp: usize;
        // SAFETY: reads the stack pointer.
        unsafe { core::arch::asm!("mov {}, sp", out(reg) sp, options(nomem, nostack)) };
        let mut p = bottom;
        while p + 4 <= sp - 256 {
            // SAFETY: [bottom, sp - 256) is RAM that no live frame or static uses.
            unsafe { (p as *mut u32).write_volatile(PAINT) };
            p += 4;
        }
    }

    /// The deepest the stack has been since [`paint`], in bytes from its top.
    pub fn high_water() -> usize {
        let (bottom, top) = bounds();
        let mut p = bottom;
        // SAFETY: reads RAM between the statics and the stack top.
        while p < top && unsafe { (p as *const u32).read_volatile() } == PAINT {
            p += 4;
        }
        top - p
    }
}
