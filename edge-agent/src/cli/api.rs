//! The server's REST API as the commands use it: a base URL and an API key, requests with
//! `Authorization: Bearer …`, and errors that name the URL and keep the transport's causes.

use anyhow::Context;
use reqwest::StatusCode;

/// Where the server's REST API is and how to reach it.
#[derive(Debug, Clone)]
pub struct Api {
    /// Base URL, e.g. `http://127.0.0.1:8080/v1`.
    pub url: String,
    /// API key.
    pub key: String,
}

impl Api {
    /// The URL of `path` (`/maps/lab`) below the base URL.
    pub fn endpoint(&self, path: &str) -> String {
        format!("{}{path}", self.url.trim_end_matches('/'))
    }

    /// `GET path`: the status and the body. Only a failed transfer is an error; it names the URL.
    pub async fn get(&self, path: &str) -> anyhow::Result<(StatusCode, String)> {
        let url = self.endpoint(path);
        let res = reqwest::Client::new()
            .get(&url)
            .bearer_auth(&self.key)
            .send()
            .await
            .with_context(|| url.clone())?;
        let status = res.status();
        let text = res.text().await.with_context(|| url.clone())?;
        Ok((status, text))
    }

    /// `POST path` with a JSON body: the status and the JSON answer (`null` when it has none).
    /// Only a failed request is an error; it names the base URL.
    pub async fn post(
        &self,
        path: &str,
        body: &serde_json::Value,
    ) -> anyhow::Result<(StatusCode, serde_json::Value)> {
        let res = reqwest::Client::new()
            .post(self.endpoint(path))
            .bearer_auth(&self.key)
            .json(body)
            .send()
            .await
            .with_context(|| self.url.clone())?;
        let status = res.status();
        let value: serde_json::Value = res.json().await.unwrap_or(serde_json::Value::Null);
        Ok((status, value))
    }
}
