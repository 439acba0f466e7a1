//! The test's own external programs: a service (chromedriver, mosquitto) started on a free port and
//! killed by its process id when dropped, and the test Python (`tools/python-env.sh`'s virtual
//! environment, or `ASTERISM_PYTHON`) run to completion.

use std::io::Write;
use std::net::TcpListener;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

/// A free TCP port of 127.0.0.1.
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

/// A running service, killed (by its own process id) when dropped.
pub struct Service {
    child: Child,
    /// The port it listens on.
    pub port: u16,
}

impl Service {
    /// Starts `command` (output discarded) and waits until it accepts TCP connections on `port`;
    /// `install` says what to install when it cannot start.
    pub async fn start(command: &mut Command, port: u16, install: &str) -> Self {
        match Self::try_start(command, port, install).await {
            Ok(service) => service,
            Err(why) => panic!("{command:?}: {why}"),
        }
    }

    /// Starts `command` as [`Service::start`] does, but says why when it exits before it listens
    /// (e.g. another process took the free port in between) or does not listen within 30 s.
    pub async fn try_start(
        command: &mut Command,
        port: u16,
        install: &str,
    ) -> Result<Self, String> {
        let child = command
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("{command:?}: {e} ({install})"));
        // Made before the wait, so a service that never listens is still killed.
        let mut service = Self { child, port };
        let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
        while tokio::time::Instant::now() < deadline {
            if let Ok(Some(status)) = service.child.try_wait() {
                return Err(format!("exited with {status} before listening on {port}"));
            }
            if std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
                return Ok(service);
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        Err(format!("did not listen on {port} within 30 s"))
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs the test Python with `args`, `stdin` on its standard input, in `dir`; its output.
pub fn python(args: &[&str], stdin: &str, dir: Option<&Path>) -> Output {
    let mut command = Command::new(asterism::bench::vision::peer::python());
    if let Some(dir) = dir {
        command.current_dir(dir);
    }
    let mut child = command
        .args(args)
        .env("NO_COLOR", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("python: {e}; run tools/test-env.sh first"));
    child
        .stdin
        .take()
        .expect("piped")
        .write_all(stdin.as_bytes())
        .expect("python reads its input");
    child.wait_with_output().expect("python ends")
}
