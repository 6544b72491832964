//! Embedding a weight file in flash at the alignment the loader requires.

/// A value placed at a 4-byte aligned address. The loader views f32 tensors in place, so a
/// weight file must start on a 4-byte boundary; `include_bytes!` alone guarantees only 1.
#[repr(C, align(4))]
pub struct Aligned<T: ?Sized>(pub T);

/// Embeds a weight file in the binary, 4-byte aligned, as a `&'static [u8]` for
/// [`Policy::new`](crate::Policy::new). The path is relative to the file that invokes the
/// macro, as for `include_bytes!`; like `include_bytes!` it also takes a macro that expands
/// to one, e.g. `concat!(env!("OUT_DIR"), "/weights.itd3")` for a file chosen by a build
/// script.
///
/// ```
/// static WEIGHTS: &[u8] = itd3_embedded::include_weights!("../../weights/itd3-compact-int8.itd3");
///
/// let policy = itd3_embedded::Policy::<'static, 1024>::new(WEIGHTS);
/// assert!(policy.is_ok());
/// ```
#[macro_export]
macro_rules! include_weights {
    ($($path:tt)+) => {{
        static FILE: &$crate::Aligned<[u8]> = &$crate::Aligned(*include_bytes!($($path)+));
        &FILE.0
    }};
}

/// Defines the panic handler of a firmware that must never panic: it calls a function that is
/// defined nowhere, so the release build links only if the optimiser removed every panic path
/// from what the firmware runs (the technique of the `panic-never` crate). A firmware crate
/// with a `find-panics` feature gets a handler that loops instead, to locate a panic path with
/// a disassembler.
///
/// ```ignore
/// #![no_std]
/// #![no_main]
/// itd3_embedded::panic_never!();
/// ```
#[macro_export]
macro_rules! panic_never {
    () => {
        #[panic_handler]
        fn panic(_: &core::panic::PanicInfo) -> ! {
            extern "Rust" {
                /// Defined nowhere: referencing it makes any reachable panic a link error.
                fn itd3_firmware_can_panic() -> !;
            }
            // SAFETY: never executed; if this handler is reachable the link fails first.
            #[cfg(not(feature = "find-panics"))]
            unsafe {
                itd3_firmware_can_panic()
            }
            #[cfg(feature = "find-panics")]
            loop {}
        }
    };
}
