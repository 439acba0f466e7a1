//! Headless Chromium driven over WebDriver (Debian's `chromium` and `chromium-driver`): the
//! live map page's benchmark and its browser test open the page this way. chromedriver runs as a
//! child on a free port, in a process group of its own that the Chromium it starts joins; the
//! group is killed by its id when the driver is dropped, so a failing test or bench leaves no
//! browser behind. Chromium fetches nothing but what the page asks for. DevTools protocol commands go through chromedriver's
//! `goog/cdp/execute`, so no second connection to the browser is needed.

use std::net::TcpListener;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::Context;
use fantoccini::{Client, ClientBuilder};
use serde_json::{Value, json};

/// What to install when chromedriver or Chromium is missing.
const INSTALL: &str = "Debian: apt-get install chromium chromium-driver";

/// A chromedriver child and the browsers it started, killed when dropped.
pub struct Driver {
    child: Child,
    /// The port it listens on (127.0.0.1).
    pub port: u16,
}

impl Driver {
    /// Starts chromedriver on a free port and waits until it listens; tries another port when
    /// the one picked was taken in between.
    pub async fn start() -> anyhow::Result<Self> {
        let mut why = Vec::new();
        for _ in 0..3 {
            match Self::try_start(free_port()?).await {
                Ok(driver) => return Ok(driver),
                Err(e) => why.push(format!("{e:#}")),
            }
        }
        anyhow::bail!("chromedriver did not start: {why:?}")
    }

    async fn try_start(port: u16) -> anyhow::Result<Self> {
        let child = Command::new("chromedriver")
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .with_context(|| format!("chromedriver ({INSTALL})"))?;
        // Made before the wait, so a driver that never listens is still killed.
        let mut driver = Self { child, port };
        let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
        while tokio::time::Instant::now() < deadline {
            if let Some(status) = driver.child.try_wait()? {
                anyhow::bail!("exited with {status} before listening on {port}");
            }
            if std::net::TcpStream::connect(("127.0.0.1", port)).is_ok() {
                return Ok(driver);
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        anyhow::bail!("did not listen on {port} within 30 s")
    }

    /// The driver's WebDriver address.
    pub fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    /// A headless Chromium session with a window of `width` × `height` CSS pixels.
    pub async fn browser(&self, width: u32, height: u32) -> anyhow::Result<Client> {
        let mut options = json!({
            "args": [
                "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-extensions", "--disable-sync",
                "--no-first-run", "--hide-scrollbars", format!("--window-size={width},{height}"),
            ]
        });
        if std::path::Path::new("/usr/bin/chromium").exists() {
            options["binary"] = json!("/usr/bin/chromium");
        }
        let Value::Object(caps) = json!({ "goog:chromeOptions": options }) else {
            unreachable!("an object")
        };
        ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
            .capabilities(caps)
            .connect(&self.url())
            .await
            .with_context(|| format!("a Chromium session ({INSTALL})"))
    }

    /// Runs DevTools protocol command `cmd` with `params` in `client`'s page; its result.
    pub async fn cdp(&self, client: &Client, cmd: &str, params: Value) -> anyhow::Result<Value> {
        let session = client
            .session_id()
            .await?
            .context("the WebDriver session has no id")?;
        let url = format!("{}/session/{session}/goog/cdp/execute", self.url());
        let res = reqwest::Client::new()
            .post(url)
            .json(&json!({ "cmd": cmd, "params": params }))
            .send()
            .await?;
        let status = res.status();
        let body: Value = res.json().await?;
        anyhow::ensure!(status.is_success(), "{cmd}: {status} {body}");
        Ok(body["value"].clone())
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        // The group's id is chromedriver's own process id (`process_group(0)`).
        let group = format!("-{}", self.child.id());
        let killed = Command::new("kill")
            .args(["-KILL", "--", &group])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
        if !killed.is_ok_and(|s| s.success()) {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// A free TCP port of 127.0.0.1.
fn free_port() -> anyhow::Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// Runs `script` in the page until it returns something other than null, for up to `secs` of
/// wall time; its value, or an error with the page's source when it stayed null.
pub async fn wait_for(client: &Client, script: &str, secs: u64) -> anyhow::Result<Value> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(secs);
    loop {
        let v = client.execute(script, vec![]).await?;
        if !v.is_null() {
            return Ok(v);
        }
        if tokio::time::Instant::now() >= deadline {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let html = client.source().await.unwrap_or_default();
    anyhow::bail!("`{script}` stayed null for {secs} s; the page:\n{html}")
}
