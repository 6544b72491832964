//! The `hil` firmware on an nRF52840-DK (PCA10056): serves the wire protocol of
//! `itd3_core::wire` on the UART the DK's on-board J-Link bridges to USB (VCOM: P0.06 TX,
//! P0.08 RX, 115,200 baud 8N1), so `itd3-train hil --port /dev/ttyACM0` drives whole
//! episodes with every action computed on the board. Cycle counts come from the DWT.
//!
//! The weight file is chosen at build time (`ITD3_WEIGHTS=weights/… cargo build --release`)
//! and read in place from flash. The binary links only if nothing it runs can panic.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use itd3_embedded::itd3_core::{Arch, Memory, ModelSpec, ObsSpec, Preset};
use itd3_embedded::scratch_floats;
use itd3_embedded::serve::serve_cortex_m;

static WEIGHTS: &[u8] =
    itd3_embedded::include_weights!(concat!(env!("OUT_DIR"), "/hil-weights.itd3"));

/// The largest model served: ITD3 at paper widths on the default observation with traces (its
/// f32 file does not fit this chip's 1 MiB of flash; its int8 file and every compact one do).
const LARGEST: ModelSpec = ModelSpec::new(Arch::Itd3, Preset::Paper, TRACED.obs_dim());
/// The default observation with the memory's traces, the longest the trainer writes.
const TRACED: ObsSpec = ObsSpec {
    memory: Memory::TRACES,
    ..ObsSpec::DEFAULT
};

/// A 32-bit peripheral register at `addr`.
fn reg(addr: usize) -> *mut u32 {
    addr as *mut u32
}

fn read(addr: usize) -> u32 {
    // SAFETY: every address used below is a register of the nRF52840 (Product Specification
    // v1.7, §5.4 CLOCK and §6.33 UART), valid for volatile access.
    unsafe { core::ptr::read_volatile(reg(addr)) }
}

fn write(addr: usize, value: u32) {
    // SAFETY: as in `read`.
    unsafe { core::ptr::write_volatile(reg(addr), value) }
}

/// The legacy (non-DMA) UART0, polled.
struct Uart;

impl Uart {
    const BASE: usize = 0x4000_2000;
    const TASKS_STARTRX: usize = Self::BASE; // offset 0x000
    const TASKS_STARTTX: usize = Self::BASE + 0x008;
    const EVENTS_RXDRDY: usize = Self::BASE + 0x108;
    const EVENTS_TXDRDY: usize = Self::BASE + 0x11C;
    const EVENTS_ERROR: usize = Self::BASE + 0x124;
    const ERRORSRC: usize = Self::BASE + 0x480;
    const ENABLE: usize = Self::BASE + 0x500;
    const PSEL_RTS: usize = Self::BASE + 0x508;
    const PSEL_TXD: usize = Self::BASE + 0x50C;
    const PSEL_CTS: usize = Self::BASE + 0x510;
    const PSEL_RXD: usize = Self::BASE + 0x514;
    const RXD: usize = Self::BASE + 0x518;
    const TXD: usize = Self::BASE + 0x51C;
    const BAUDRATE: usize = Self::BASE + 0x524;
    const BAUD_115200: u32 = 0x01D7_E000;
    const DISCONNECTED: u32 = 0xFFFF_FFFF;

    /// Starts the crystal oscillator (the UART's baud clock is then accurate), then the UART
    /// on the DK's VCOM pins.
    fn vcom() -> Self {
        const CLOCK_TASKS_HFCLKSTART: usize = 0x4000_0000;
        const CLOCK_EVENTS_HFCLKSTARTED: usize = 0x4000_0100;
        write(CLOCK_EVENTS_HFCLKSTARTED, 0);
        write(CLOCK_TASKS_HFCLKSTART, 1);
        while read(CLOCK_EVENTS_HFCLKSTARTED) == 0 {}
        write(Self::PSEL_TXD, 6);
        write(Self::PSEL_RXD, 8);
        write(Self::PSEL_RTS, Self::DISCONNECTED);
        write(Self::PSEL_CTS, Self::DISCONNECTED);
        write(Self::BAUDRATE, Self::BAUD_115200);
        write(Self::ENABLE, 4);
        write(Self::EVENTS_RXDRDY, 0);
        write(Self::EVENTS_TXDRDY, 0);
        write(Self::TASKS_STARTRX, 1);
        write(Self::TASKS_STARTTX, 1);
        Self
    }

    fn receive(&self) -> u8 {
        loop {
            if read(Self::EVENTS_ERROR) != 0 {
                // overrun, framing or break: the frame's CRC fails and the host hears of it
                write(Self::ERRORSRC, read(Self::ERRORSRC));
                write(Self::EVENTS_ERROR, 0);
            }
            if read(Self::EVENTS_RXDRDY) != 0 {
                write(Self::EVENTS_RXDRDY, 0);
                return read(Self::RXD) as u8;
            }
        }
    }

    fn transmit(&self, bytes: &[u8]) {
        for &b in bytes {
            write(Self::TXD, b as u32);
            while read(Self::EVENTS_TXDRDY) == 0 {}
            write(Self::EVENTS_TXDRDY, 0);
        }
    }
}

#[entry]
fn main() -> ! {
    let uart = Uart::vcom();
    serve_cortex_m::<{ scratch_floats(&LARGEST) }>(WEIGHTS, || uart.receive(), |b| uart.transmit(b))
}

itd3_embedded::panic_never!();
