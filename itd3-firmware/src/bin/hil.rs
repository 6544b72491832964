//! Hardware in the loop on the emulated Cortex-M4F (QEMU `mps2-an386`): serves the wire
//! protocol of `itd3_core::wire` on UART0 (the CMSDK APB UART at `0x4000_4000`), so that a host
//! (`itd3-train hil --qemu`) drives whole episodes with every action computed here.
//!
//! The weight file is chosen at build time (`ITD3_WEIGHTS=weights/… cargo build --release
//! --bin hil`, see `build.rs`) and read in place from flash. Like `no_panic`, this binary links
//! only if nothing it runs, the serving loop included, can panic.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use itd3_embedded::itd3_core::{Arch, Memory, ModelSpec, ObsSpec, Preset};
use itd3_embedded::scratch_floats;
use itd3_embedded::serve::serve_cortex_m;

static WEIGHTS: &[u8] =
    itd3_embedded::include_weights!(concat!(env!("OUT_DIR"), "/hil-weights.itd3"));

/// The largest model served: ITD3 at paper widths on the default observation with traces
/// (any smaller one, TD3 or compact, fits too).
const LARGEST: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Paper, TRACED.obs_dim());
/// The default observation with the memory's traces, the longest the trainer writes.
const TRACED: ObsSpec = ObsSpec {
    memory: Memory::TRACES,
    ..ObsSpec::DEFAULT
};

/// The CMSDK APB UART (ARM DDI 0479C, §4.3), polled.
struct CmsdkUart {
    base: usize,
}

impl CmsdkUart {
    const DATA: usize = 0x00;
    const STATE: usize = 0x04;
    const CTRL: usize = 0x08;
    const BAUDDIV: usize = 0x10;
    const TX_FULL: u32 = 1 << 0;
    const RX_FULL: u32 = 1 << 1;

    /// UART0 of the MPS2 boards, enabled both ways at 115,200 baud from the 25 MHz clock.
    fn uart0() -> Self {
        let uart = Self { base: 0x4000_4000 };
        uart.write(Self::BAUDDIV, 25_000_000 / 115_200);
        uart.write(Self::CTRL, 0b11);
        // Reading DATA empties the receive buffer; it is also what makes QEMU's model start
        // taking input from its character device (enabling RX alone does not wake QEMU's
        // main loop, so the first byte would never arrive).
        let _ = uart.read(Self::DATA);
        uart
    }

    fn read(&self, reg: usize) -> u32 {
        // SAFETY: `base + reg` is a register of the UART, valid for volatile access.
        unsafe { core::ptr::read_volatile((self.base + reg) as *const u32) }
    }

    fn write(&self, reg: usize, value: u32) {
        // SAFETY: as in `read`.
        unsafe { core::ptr::write_volatile((self.base + reg) as *mut u32, value) }
    }

    fn receive(&self) -> u8 {
        while self.read(Self::STATE) & Self::RX_FULL == 0 {}
        self.read(Self::DATA) as u8
    }

    fn transmit(&self, bytes: &[u8]) {
        for &b in bytes {
            while self.read(Self::STATE) & Self::TX_FULL != 0 {}
            self.write(Self::DATA, b as u32);
        }
    }
}

#[entry]
fn main() -> ! {
    let uart = CmsdkUart::uart0();
    // (QEMU does not model the DWT: the counter finds it stopped and reports no cycles.)
    serve_cortex_m::<{ scratch_floats(&LARGEST) }>(WEIGHTS, || uart.receive(), |b| uart.transmit(b))
}

itd3_embedded::panic_never!();
