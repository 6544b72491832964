//! The emulated board: `qemu-system-arm` (machine `mps2-an386`, a Cortex-M4F) running the `hil`
//! firmware, its UART0 on a Unix socket of a private temporary directory (no network).

use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use super::{HilError, POLL};

/// Where `cd itd3-firmware && cargo build --release --bin hil` puts the firmware.
pub const DEFAULT_FIRMWARE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../itd3-firmware/target/thumbv7em-none-eabihf/release/hil"
);

/// How long QEMU may take to open its socket.
const START_TIMEOUT: Duration = Duration::from_secs(10);

/// A running QEMU; dropping it stops QEMU and removes its socket directory.
pub struct Qemu {
    child: Child,
    dir: PathBuf,
}

impl Qemu {
    /// Starts `firmware` under QEMU and connects to its UART; the stream's reads time out
    /// after [`POLL`].
    pub fn start(firmware: &Path) -> Result<(Self, UnixStream), HilError> {
        if !firmware.is_file() {
            return Err(HilError::Qemu(format!(
                "no firmware at {}: build it with `cd itd3-firmware && cargo build --release --bin hil` \
                 (ITD3_WEIGHTS=<weight file> to serve another file)",
                firmware.display()
            )));
        }
        static STARTED: AtomicU32 = AtomicU32::new(0);
        let dir = std::env::temp_dir().join(format!(
            "itd3-hil-{}-{}",
            std::process::id(),
            STARTED.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&dir)
            .map_err(|e| HilError::Qemu(format!("cannot create {}: {e}", dir.display())))?;
        let socket = dir.join("uart0.sock");
        let chardev = format!(
            "socket,id=uart0,path={},server=on,wait=on",
            socket.display()
        );
        let child = Command::new("qemu-system-arm")
            .args(["-cpu", "cortex-m4", "-machine", "mps2-an386"])
            .args(["-display", "none", "-monitor", "none", "-nodefaults"])
            .args(["-chardev", &chardev, "-serial", "chardev:uart0"])
            .arg("-kernel")
            .arg(firmware)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| {
                let _ = std::fs::remove_dir_all(&dir);
                HilError::Qemu(if e.kind() == std::io::ErrorKind::NotFound {
                    "qemu-system-arm not found (Debian/Ubuntu: apt-get install qemu-system-arm)"
                        .to_string()
                } else {
                    format!("cannot start qemu-system-arm: {e}")
                })
            })?;
        let mut qemu = Self { child, dir };
        let started = Instant::now();
        let stream = loop {
            if let Ok(s) = UnixStream::connect(&socket) {
                break s;
            }
            if let Ok(Some(status)) = qemu.child.try_wait() {
                let mut err = String::new();
                if let Some(mut e) = qemu.child.stderr.take() {
                    let _ = std::io::Read::read_to_string(&mut e, &mut err);
                }
                return Err(HilError::Qemu(format!(
                    "exited with {status}: {}",
                    err.trim()
                )));
            }
            if started.elapsed() > START_TIMEOUT {
                return Err(HilError::Qemu(format!(
                    "its UART socket did not open within {START_TIMEOUT:?}"
                )));
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        stream.set_read_timeout(Some(POLL))?;
        Ok((qemu, stream))
    }

    /// QEMU's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for Qemu {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
