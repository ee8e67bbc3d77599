//! Zenoh glue shared by the three binaries (planner-service, riskmap-publisher, uav-sim):
//! the flattenable CLI arguments, the configs, session opening, and typed put / query /
//! reply helpers over the `common::wire` codec.
//!
//! Multicast scouting is OFF unless asked for: it is blocked or misbehaves in containers and
//! CI, and explicit endpoints make every deployment reproducible.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, anyhow};
use common::wire::{
    self, ErrorCode, ErrorReply, WireEncoding, WireError, WireMessage, decode, encode,
};
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, QueryTarget};
use zenoh::sample::Sample;
use zenoh::{Config, Session};

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ZenohMode {
    Peer,
    Client,
    Router,
}

impl ZenohMode {
    fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
            ZenohMode::Router => "router",
        }
    }
}

/// Zenoh options every binary flattens into its arguments (`#[command(flatten)]`).
/// Precedence: zenoh defaults < `--zenoh-config` file < these flags.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// Zenoh JSON5 configuration file (the flags below override it).
    #[arg(long = "zenoh-config", value_name = "FILE.json5")]
    pub zenoh_config: Option<PathBuf>,
    /// Session mode.
    #[arg(long = "mode", value_enum, value_name = "MODE")]
    pub mode: Option<ZenohMode>,
    /// Endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(short = 'e', long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(short = 'l', long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Keep UDP multicast scouting off (the default; accepted for zenohd-style command lines).
    #[arg(long = "no-multicast-scouting", conflicts_with = "multicast_scouting")]
    pub no_multicast_scouting: bool,
    /// Turn UDP multicast scouting on (off by default, also when a config file enables it).
    #[arg(long = "multicast-scouting")]
    pub multicast_scouting: bool,
    /// Extra Zenoh config entry KEY:VALUE (JSON5 value), e.g.
    /// `transport/link/tx/lease:3000` (repeatable, applied last).
    #[arg(long = "zenoh-cfg", value_name = "KEY:VALUE")]
    pub zenoh_cfg: Vec<String>,
}

fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow!("{e}")
}

impl ZenohArgs {
    /// Builds the Zenoh config, naming the flag or file at fault on error.
    pub fn to_config(&self) -> anyhow::Result<Config> {
        let mut c = match &self.zenoh_config {
            Some(path) => Config::from_file(path)
                .map_err(zerr)
                .with_context(|| format!("reading Zenoh config {}", path.display()))?,
            None => Config::default(),
        };
        if let Some(mode) = self.mode {
            c.insert_json5("mode", &format!("\"{}\"", mode.as_str()))
                .map_err(zerr)
                .context("--mode")?;
        }
        if !self.connect.is_empty() {
            c.insert_json5("connect/endpoints", &serde_json::to_string(&self.connect)?)
                .map_err(zerr)
                .with_context(|| format!("--connect {}", self.connect.join(",")))?;
        }
        if !self.listen.is_empty() {
            c.insert_json5("listen/endpoints", &serde_json::to_string(&self.listen)?)
                .map_err(zerr)
                .with_context(|| format!("--listen {}", self.listen.join(",")))?;
        }
        let multicast = self.multicast_scouting && !self.no_multicast_scouting;
        c.insert_json5(
            "scouting/multicast/enabled",
            if multicast { "true" } else { "false" },
        )
        .map_err(zerr)
        .context("scouting/multicast/enabled")?;
        for kv in &self.zenoh_cfg {
            let (k, v) = kv
                .split_once(':')
                .with_context(|| format!("--zenoh-cfg {kv:?}: expected KEY:VALUE"))?;
            c.insert_json5(k, v)
                .map_err(zerr)
                .with_context(|| format!("--zenoh-cfg {kv:?}"))?;
        }
        Ok(c)
    }
}

/// The one-process demo: a peer that opens no socket and never scouts. Share one session
/// (it is a cheap clone) between the components: two such sessions cannot see each other.
pub fn embedded_config() -> Config {
    let mut c = Config::default();
    for (k, v) in [
        ("mode", r#""peer""#),
        ("listen/endpoints", "[]"),
        ("scouting/multicast/enabled", "false"),
        ("scouting/gossip/enabled", "false"),
    ] {
        c.insert_json5(k, v)
            .expect("static embedded config is valid");
    }
    c
}

/// A loopback peer for tests and local runs: listens on `127.0.0.1:listen` when given,
/// connects to the given loopback ports, no multicast, no gossip.
pub fn loopback_peer(listen: Option<u16>, connect: &[u16]) -> Config {
    let mut c = embedded_config();
    if let Some(p) = listen {
        c.insert_json5("listen/endpoints", &format!(r#"["tcp/127.0.0.1:{p}"]"#))
            .expect("loopback endpoint is valid");
    }
    if !connect.is_empty() {
        let eps: Vec<String> = connect
            .iter()
            .map(|p| format!("tcp/127.0.0.1:{p}"))
            .collect();
        c.insert_json5(
            "connect/endpoints",
            &serde_json::to_string(&eps).expect("strings serialize"),
        )
        .expect("loopback endpoints are valid");
    }
    c
}

/// An in-process router on `127.0.0.1:port` (tests, local demos): no multicast, no gossip.
pub fn loopback_router(port: u16) -> Config {
    let mut c = embedded_config();
    c.insert_json5("mode", r#""router""#)
        .expect("router mode is valid");
    c.insert_json5("listen/endpoints", &format!(r#"["tcp/127.0.0.1:{port}"]"#))
        .expect("loopback endpoint is valid");
    c
}

/// A client of the router on `127.0.0.1:port`.
pub fn loopback_client(port: u16) -> Config {
    let mut c = embedded_config();
    c.insert_json5("mode", r#""client""#)
        .expect("client mode is valid");
    c.insert_json5("connect/endpoints", &format!(r#"["tcp/127.0.0.1:{port}"]"#))
        .expect("loopback endpoint is valid");
    c
}

/// Opens a session (with context for the error).
pub async fn open(config: Config) -> anyhow::Result<Session> {
    zenoh::open(config)
        .await
        .map_err(zerr)
        .context("opening the Zenoh session")
}

/// A watch channel that turns true on Ctrl-C or SIGTERM (containers send SIGTERM).
/// Must be called inside a tokio runtime.
pub fn shutdown_on_signal() -> tokio::sync::watch::Receiver<bool> {
    let (tx, rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            match signal(SignalKind::terminate()) {
                Ok(mut term) => {
                    tokio::select! {
                        _ = tokio::signal::ctrl_c() => {}
                        _ = term.recv() => {}
                    }
                }
                Err(_) => {
                    let _ = tokio::signal::ctrl_c().await;
                }
            }
        }
        #[cfg(not(unix))]
        {
            let _ = tokio::signal::ctrl_c().await;
        }
        tracing::info!("shutdown requested");
        let _ = tx.send(true);
    });
    rx
}

/// Resolves when `shutdown` turns true (or its sender is gone).
pub async fn wait_shutdown(shutdown: &mut tokio::sync::watch::Receiver<bool>) {
    while !*shutdown.borrow() {
        if shutdown.changed().await.is_err() {
            return;
        }
    }
}

// ---------------------------------------------------------------------------------------
// Encodings and typed payloads.
// ---------------------------------------------------------------------------------------

/// The Zenoh encoding put on payloads of `enc`.
pub fn zenoh_encoding(enc: WireEncoding) -> Encoding {
    match enc {
        WireEncoding::Json => Encoding::APPLICATION_JSON,
        WireEncoding::Bincode => Encoding::APPLICATION_OCTET_STREAM.with_schema("riskplan-bincode"),
    }
}

/// The codec for a received Zenoh encoding.
pub fn wire_encoding(enc: &Encoding) -> Result<WireEncoding, WireError> {
    WireEncoding::from_mime(&enc.to_string())
}

/// Decodes a payload, checking its size before copying it out of Zenoh's buffers.
pub fn decode_zbytes<T: WireMessage>(payload: &ZBytes, enc: WireEncoding) -> Result<T, WireError> {
    if payload.len() > T::MAX_BYTES {
        return Err(WireError::TooLarge {
            kind: T::KIND,
            len: payload.len(),
            max: T::MAX_BYTES,
        });
    }
    decode(&payload.to_bytes(), enc)
}

/// Decodes a sample by its own encoding.
pub fn decode_sample<T: WireMessage>(sample: &Sample) -> Result<T, WireError> {
    let enc = wire_encoding(sample.encoding())?;
    decode_zbytes(sample.payload(), enc)
}

/// The encoding a reply to `query` must use: the request payload's encoding, else the
/// `enc=json|bincode` selector parameter, else bincode. Unsupported encodings get JSON
/// (readable by anyone) together with the error.
pub fn reply_encoding(query: &Query) -> Result<WireEncoding, WireError> {
    if query.payload().is_some_and(|p| !p.is_empty())
        && let Some(e) = query.encoding()
    {
        return wire_encoding(e);
    }
    match query.parameters().get("enc") {
        Some(s) => s.parse().map_err(|_| WireError::UnsupportedEncoding {
            encoding: format!("enc={s}"),
        }),
        None => Ok(WireEncoding::Bincode),
    }
}

/// Decodes a query's payload. On failure returns the error and the encoding to answer in.
pub fn decode_query<T: WireMessage>(
    query: &Query,
) -> Result<(T, WireEncoding), (WireError, WireEncoding)> {
    let enc = reply_encoding(query).map_err(|e| (e, WireEncoding::Json))?;
    let payload = match query.payload() {
        Some(p) if !p.is_empty() => p,
        _ => return Err((WireError::Empty { kind: T::KIND }, enc)),
    };
    decode_zbytes(payload, enc)
        .map(|m| (m, enc))
        .map_err(|e| (e, enc))
}

/// Replies with a message on the query's own key.
pub async fn reply_msg<T: WireMessage>(
    query: &Query,
    msg: &T,
    enc: WireEncoding,
) -> anyhow::Result<()> {
    let bytes = encode(msg, enc)?;
    query
        .reply(query.key_expr().clone(), bytes)
        .encoding(zenoh_encoding(enc))
        .await
        .map_err(zerr)
        .with_context(|| format!("replying on {}", query.key_expr()))
}

/// Replies with an [`ErrorReply`] through Zenoh's error channel.
pub async fn reply_error(query: &Query, err: &ErrorReply, enc: WireEncoding) -> anyhow::Result<()> {
    let bytes = encode(err, enc)?;
    query
        .reply_err(bytes)
        .encoding(zenoh_encoding(enc))
        .await
        .map_err(zerr)
        .with_context(|| format!("replying an error on {}", query.key_expr()))
}

/// Puts a message on `key`. Use `CongestionControl::Block` for map data and paths (Drop
/// silently loses large messages), `Drop` for high-rate small topics such as UAV state.
pub async fn put_msg<T: WireMessage>(
    session: &Session,
    key: &str,
    msg: &T,
    enc: WireEncoding,
    cc: CongestionControl,
) -> anyhow::Result<()> {
    let bytes = encode(msg, enc)?;
    put_bytes(session, key, bytes.into(), enc, cc, T::KIND).await
}

/// [`put_msg`] of a message already encoded in `enc` (`kind` names it in errors).
pub async fn put_bytes(
    session: &Session,
    key: &str,
    bytes: ZBytes,
    enc: WireEncoding,
    cc: CongestionControl,
    kind: &str,
) -> anyhow::Result<()> {
    session
        .put(key, bytes)
        .encoding(zenoh_encoding(enc))
        .congestion_control(cc)
        .await
        .map_err(zerr)
        .with_context(|| format!("putting {kind} on {key}"))
}

/// Why a typed query failed.
#[derive(Debug, thiserror::Error)]
pub enum QueryError {
    /// No queryable answered (none known yet, pitfall 5): wait for its liveliness and retry.
    #[error("no reply on {key} (is the service up?)")]
    NoReply { key: String },
    /// The service answered with a typed error.
    #[error("{0}")]
    Remote(ErrorReply),
    /// An error reply that is not ours, e.g. Zenoh's own "Timeout".
    #[error("error reply on {key}: {text}")]
    Other { key: String, text: String },
    /// The reply did not decode.
    #[error("bad reply on {key}: {source}")]
    Wire {
        key: String,
        #[source]
        source: WireError,
    },
    #[error("zenoh: {0}")]
    Zenoh(String),
}

impl QueryError {
    /// The remote error code, when the service sent one.
    pub fn code(&self) -> Option<ErrorCode> {
        match self {
            QueryError::Remote(e) => Some(e.code),
            _ => None,
        }
    }
}

/// Sends `req` to `key` and decodes the first reply as `Resp` (or as an [`ErrorReply`]).
pub async fn query<Req: WireMessage, Resp: WireMessage>(
    session: &Session,
    key: &str,
    req: &Req,
    enc: WireEncoding,
    timeout: Duration,
) -> Result<Resp, QueryError> {
    let bytes = encode(req, enc).map_err(|source| QueryError::Wire {
        key: key.to_string(),
        source,
    })?;
    query_bytes(session, key, bytes, zenoh_encoding(enc), timeout).await
}

/// Like [`query`] with a raw payload and encoding (tests send malformed payloads this way).
pub async fn query_bytes<Resp: WireMessage>(
    session: &Session,
    key: &str,
    payload: Vec<u8>,
    encoding: Encoding,
    timeout: Duration,
) -> Result<Resp, QueryError> {
    let sample = query_sample(session, key, payload, encoding, timeout).await?;
    decode_sample::<Resp>(&sample).map_err(|source| QueryError::Wire {
        key: key.to_string(),
        source,
    })
}

/// Sends a query and returns the first OK reply's sample undecoded (large replies such as
/// snapshots are then decoded off the async runtime). Error replies are decoded.
pub async fn query_sample(
    session: &Session,
    key: &str,
    payload: Vec<u8>,
    encoding: Encoding,
    timeout: Duration,
) -> Result<Sample, QueryError> {
    let mut get = session
        .get(key)
        .target(QueryTarget::BestMatching)
        .timeout(timeout);
    if !payload.is_empty() {
        get = get.payload(payload).encoding(encoding);
    }
    let replies = get.await.map_err(|e| QueryError::Zenoh(e.to_string()))?;
    let Ok(reply) = replies.recv_async().await else {
        return Err(QueryError::NoReply {
            key: key.to_string(),
        });
    };
    match reply.into_result() {
        Ok(sample) => Ok(sample),
        Err(err) => {
            let decoded = wire_encoding(err.encoding())
                .ok()
                .and_then(|enc| decode_zbytes::<ErrorReply>(err.payload(), enc).ok());
            match decoded {
                Some(e) => Err(QueryError::Remote(e)),
                None => Err(QueryError::Other {
                    key: key.to_string(),
                    text: String::from_utf8_lossy(&err.payload().to_bytes())
                        .chars()
                        .take(500)
                        .collect(),
                }),
            }
        }
    }
}

/// Waits until a liveliness token matching `key_expr` exists (e.g. a planner), so that the
/// first query does not race the queryable's declaration. Returns false on timeout.
pub async fn wait_for_token(session: &Session, key_expr: &str, timeout: Duration) -> bool {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        if let Ok(replies) = session
            .liveliness()
            .get(key_expr)
            .timeout(Duration::from_millis(500))
            .await
        {
            while let Ok(r) = replies.recv_async().await {
                if r.result().is_ok() {
                    return true;
                }
            }
        }
        if tokio::time::Instant::now() >= deadline {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A short node id for liveliness tokens: `<role>-<zid>`.
pub fn node_id(role: wire::Role, session: &Session) -> String {
    let zid = session.zid().to_string();
    let short: String = zid.chars().take(16).collect();
    format!("{role}-{short}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        z: ZenohArgs,
    }

    #[test]
    fn flags_build_the_config() {
        let cli = Cli::try_parse_from([
            "x",
            "--mode",
            "client",
            "-e",
            "tcp/127.0.0.1:17001",
            "-l",
            "tcp/127.0.0.1:17002",
            "--zenoh-cfg",
            "transport/link/tx/lease:3000",
        ])
        .unwrap();
        let c = cli.z.to_config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), r#""client""#);
        assert_eq!(
            c.get_json("connect/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:17001"]"#
        );
        assert_eq!(
            c.get_json("listen/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:17002"]"#
        );
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "3000");

        let on = Cli::try_parse_from(["x", "--multicast-scouting"]).unwrap();
        assert_eq!(
            on.z.to_config()
                .unwrap()
                .get_json("scouting/multicast/enabled")
                .unwrap(),
            "true"
        );
        assert!(
            Cli::try_parse_from(["x", "--multicast-scouting", "--no-multicast-scouting"]).is_err()
        );
    }

    #[test]
    fn bad_flags_name_themselves() {
        let cli = Cli::try_parse_from(["x", "-e", "nonsense"]).unwrap();
        let e = format!("{:#}", cli.z.to_config().unwrap_err());
        assert!(e.contains("--connect nonsense"), "{e}");
        let cli = Cli::try_parse_from(["x", "--zenoh-cfg", "novalue"]).unwrap();
        let e = format!("{:#}", cli.z.to_config().unwrap_err());
        assert!(e.contains("KEY:VALUE"), "{e}");
        let cli = Cli::try_parse_from(["x", "--zenoh-config", "/nonexistent/z.json5"]).unwrap();
        let e = format!("{:#}", cli.z.to_config().unwrap_err());
        assert!(e.contains("/nonexistent/z.json5"), "{e}");
    }

    #[test]
    fn encodings_map_both_ways() {
        for enc in [WireEncoding::Bincode, WireEncoding::Json] {
            assert_eq!(wire_encoding(&zenoh_encoding(enc)).unwrap(), enc);
        }
        assert_eq!(
            wire_encoding(&Encoding::ZENOH_BYTES).unwrap(),
            WireEncoding::Bincode
        );
        assert!(wire_encoding(&Encoding::TEXT_PLAIN).is_err());
    }

    #[test]
    fn embedded_and_loopback_configs() {
        let c = embedded_config();
        assert_eq!(c.get_json("listen/endpoints").unwrap(), "[]");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        let c = loopback_peer(Some(17010), &[17011, 17012]);
        assert_eq!(
            c.get_json("connect/endpoints").unwrap(),
            r#"["tcp/127.0.0.1:17011","tcp/127.0.0.1:17012"]"#
        );
    }
}
