//! Who may call: optional API keys, shared by REST (`Authorization: Bearer …`) and gRPC (`authorization`
//! metadata), and short-lived event-stream tickets for browsers (EventSource cannot send headers).
//!
//! The keys file has one key per line, `NAME KEY`; blank lines and `#` comments are ignored. The name is
//! who owns the jobs submitted with the key, so a key is rotated by adding a second line with the same
//! name and a new key, then removing the old line: jobs keep their owner. The file is re-read when it
//! changes (checked every two seconds) and on SIGHUP; a file that no longer parses leaves the previous
//! keys in force.
//!
//! Keys are kept only as SHA-256 digests and compared in constant time against every digest (no early
//! exit, so timing tells neither which key nor how much of it matched). Neither keys nor tickets are
//! ever logged: errors name the line of the file, never its text.

use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use hmac::{Hmac, KeyInit, Mac};
use sha2::{Digest, Sha256};
use subtle::{ConditionallySelectable, ConstantTimeEq};
use thiserror::Error;

use crate::error::ServiceError;
use crate::jobs::Caller;
use crate::jobs::metrics as m;

/// Shortest accepted key: 128 bits of entropy as hex or base64 need at least this many characters.
pub const MIN_KEY_LEN: usize = 16;
/// How long an event-stream ticket opens streams by default (`--ticket-ttl`): long enough for a page to
/// open its stream, short enough that a copied URL soon opens nothing.
pub const TICKET_TTL: Duration = Duration::from_secs(300);

#[derive(Debug, Error, PartialEq)]
pub enum KeysFileError {
    #[error("reading the API keys file {path}: {message}")]
    Read { path: String, message: String },
    #[error("API keys file {path}, line {line}: {message}")]
    Line { path: String, line: usize, message: String },
    #[error("the API keys file {path} has no keys")]
    Empty { path: String },
}

struct Entry {
    name: String,
    digest: [u8; 32],
    /// The key's secret for tickets, derived from (not equal to) the key.
    ticket_secret: [u8; 32],
}

/// One version of the keys file.
#[derive(Default)]
pub struct KeySet {
    entries: Vec<Entry>,
}

fn digest(domain: &[u8], key: &[u8]) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(domain);
    h.update(key);
    h.finalize().into()
}

fn valid_name(n: &str) -> bool {
    (1..=64).contains(&n.len()) && n.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

impl KeySet {
    pub fn parse(path: &str, text: &str) -> Result<KeySet, KeysFileError> {
        let mut entries: Vec<Entry> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let bad = |message: &str| KeysFileError::Line {
                path: path.to_string(),
                line: i + 1,
                message: message.to_string(),
            };
            let mut parts = line.split_whitespace();
            let (Some(name), Some(key), None) = (parts.next(), parts.next(), parts.next()) else {
                return Err(bad("expected `NAME KEY` (two fields separated by spaces)"));
            };
            if !valid_name(name) {
                return Err(bad("the name must be 1 to 64 letters, digits, `_` or `-`"));
            }
            if key.len() < MIN_KEY_LEN || !key.bytes().all(|b| b.is_ascii_graphic()) {
                return Err(bad(&format!(
                    "the key must be at least {MIN_KEY_LEN} printable characters without spaces"
                )));
            }
            let d = digest(b"taskplace-api-key\0", key.as_bytes());
            if entries.iter().any(|e| e.digest == d) {
                return Err(bad("this key is already listed on an earlier line"));
            }
            entries.push(Entry {
                name: name.to_string(),
                digest: d,
                ticket_secret: digest(b"taskplace-event-ticket\0", key.as_bytes()),
            });
        }
        if entries.is_empty() {
            return Err(KeysFileError::Empty { path: path.to_string() });
        }
        Ok(KeySet { entries })
    }

    /// The name of the key, checked against every key in constant time.
    pub fn authenticate(&self, presented: &str) -> Option<&str> {
        self.find(presented).map(|e| e.name.as_str())
    }

    /// The entry of the key, checked against every key in constant time.
    fn find(&self, presented: &str) -> Option<&Entry> {
        let d = digest(b"taskplace-api-key\0", presented.as_bytes());
        let mut found = u32::MAX;
        for (i, e) in self.entries.iter().enumerate() {
            let eq = e.digest.ct_eq(&d);
            found = u32::conditional_select(&found, &(i as u32), eq);
        }
        self.entries.get(found as usize)
    }

    /// Names, for the start-up log.
    pub fn names(&self) -> Vec<&str> {
        let mut v: Vec<&str> = self.entries.iter().map(|e| e.name.as_str()).collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    fn ticket_mac(secret: &[u8; 32], job_id: &str, name: &str, expires: u64) -> Hmac<Sha256> {
        let mut mac = <Hmac<Sha256> as KeyInit>::new_from_slice(secret).expect("HMAC takes any key length");
        mac.update(format!("v1|{job_id}|{name}|{expires}").as_bytes());
        mac
    }
}

/// Which key of the file a request came with: its digest, so that what it signs (tickets) can be tied to
/// that key and not merely to its name. Never the key itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeyId([u8; 32]);

fn unix_now() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

/// The API keys of a running server, reloadable.
pub struct ApiKeys {
    path: PathBuf,
    current: RwLock<(Arc<KeySet>, [u8; 32])>,
    /// How long a ticket opens streams (whole seconds, as tickets say their expiry).
    ticket_ttl: Duration,
}

impl ApiKeys {
    pub fn load(path: &Path) -> Result<ApiKeys, KeysFileError> {
        let (set, fingerprint) = Self::read(path)?;
        Ok(ApiKeys {
            path: path.to_path_buf(),
            current: RwLock::new((Arc::new(set), fingerprint)),
            ticket_ttl: TICKET_TTL,
        })
    }

    /// Tickets that open streams for `ttl` (at least a second) instead of [`TICKET_TTL`].
    pub fn with_ticket_ttl(mut self, ttl: Duration) -> Self {
        self.ticket_ttl = ttl.max(Duration::from_secs(1));
        self
    }

    fn read(path: &Path) -> Result<(KeySet, [u8; 32]), KeysFileError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| KeysFileError::Read {
            path: shown.clone(),
            message: e.to_string(),
        })?;
        Ok((KeySet::parse(&shown, &text)?, digest(b"", text.as_bytes())))
    }

    /// Re-read the file. `Ok(true)` when the keys changed; on error the previous keys stay in force.
    pub fn reload(&self) -> Result<bool, KeysFileError> {
        let (set, fingerprint) = Self::read(&self.path)?;
        let mut cur = self.current.write().expect("keys lock");
        if cur.1 == fingerprint {
            return Ok(false);
        }
        *cur = (Arc::new(set), fingerprint);
        Ok(true)
    }

    pub fn keys(&self) -> Arc<KeySet> {
        self.current.read().expect("keys lock").0.clone()
    }

    /// A ticket that opens the event stream of one job for the ticket lifetime, as the key's owner, signed
    /// with the secret of the key that asked: it works exactly as long as that key is in the file.
    /// `None` if the key was removed meanwhile.
    pub fn ticket(&self, key: &KeyId, job_id: &str) -> Option<(String, u64)> {
        let keys = self.keys();
        let e = keys.entries.iter().find(|e| e.digest == key.0)?;
        let expires = unix_now() + self.ticket_ttl.as_secs();
        let mac = KeySet::ticket_mac(&e.ticket_secret, job_id, &e.name, expires)
            .finalize()
            .into_bytes();
        Some((format!("v1.{}.{expires}.{}", e.name, hex::encode(mac)), expires))
    }

    /// The owner a ticket speaks for, if it is valid for this job now and the key that asked for it is
    /// still listed. Every current key of the owner is tried, in constant time over all of them (no
    /// early exit), since the ticket does not say which one signed it.
    pub fn verify_ticket(&self, ticket: &str, job_id: &str) -> Option<String> {
        let mut parts = ticket.split('.');
        let (Some("v1"), Some(name), Some(exp), Some(mac), None) =
            (parts.next(), parts.next(), parts.next(), parts.next(), parts.next())
        else {
            return None;
        };
        let expires: u64 = exp.parse().ok()?;
        if expires < unix_now() {
            return None;
        }
        let mac = hex::decode(mac).ok()?;
        let keys = self.keys();
        let ok = keys
            .entries
            .iter()
            .filter(|e| e.name == name)
            .fold(subtle::Choice::from(0), |ok, e| {
                let expected = KeySet::ticket_mac(&e.ticket_secret, job_id, name, expires)
                    .finalize()
                    .into_bytes();
                ok | expected.as_slice().ct_eq(&mac)
            });
        bool::from(ok).then(|| name.to_string())
    }

    /// Reload when the file changes (polled every two seconds) or on SIGHUP, until `stop`.
    pub async fn watch(self: Arc<Self>, stop: tokio_util::sync::CancellationToken) {
        #[cfg(unix)]
        let mut hup = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup()).ok();
        loop {
            #[cfg(unix)]
            let hangup = async {
                match hup.as_mut() {
                    Some(s) => {
                        s.recv().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            #[cfg(not(unix))]
            let hangup = std::future::pending::<()>();
            tokio::select! {
                _ = stop.cancelled() => return,
                _ = tokio::time::sleep(Duration::from_secs(2)) => {}
                _ = hangup => tracing::info!("SIGHUP: reloading the API keys"),
            }
            match self.reload() {
                Ok(true) => tracing::info!(keys = ?self.keys().names(), "API keys reloaded"),
                Ok(false) => {}
                Err(e) => tracing::error!(error = %e, "API keys not reloaded; the previous keys stay in force"),
            }
        }
    }
}

/// How a server decides who calls.
#[derive(Clone)]
pub enum Auth {
    /// No keys: every request is [`Caller::Open`].
    Open,
    Keys(Arc<ApiKeys>),
}

fn refused(reason: &'static str, message: &str) -> ServiceError {
    ::metrics::counter!(m::AUTH_FAILURES, "reason" => reason).increment(1);
    ServiceError::Unauthenticated(message.to_string())
}

impl Auth {
    /// The caller of a request with this `Authorization` header / metadata value.
    pub fn caller(&self, authorization: Option<&[u8]>) -> Result<Caller, ServiceError> {
        self.identify(authorization).map(|(caller, _)| caller)
    }

    /// The caller, and which key it presented (none without keys).
    pub fn identify(&self, authorization: Option<&[u8]>) -> Result<(Caller, Option<KeyId>), ServiceError> {
        let keys = match self {
            Auth::Open => return Ok((Caller::Open, None)),
            Auth::Keys(k) => k,
        };
        let Some(value) = authorization else {
            return Err(refused(
                "missing",
                "this server needs an API key: send `Authorization: Bearer <key>`",
            ));
        };
        let value = std::str::from_utf8(value).unwrap_or("").trim();
        let token = match value.split_once(' ') {
            Some((scheme, rest)) if scheme.eq_ignore_ascii_case("bearer") => rest.trim(),
            _ => {
                return Err(refused("malformed", "the authorization must be `Bearer <key>`"));
            }
        };
        match keys.keys().find(token) {
            Some(e) => Ok((Caller::Key(e.name.clone()), Some(KeyId(e.digest)))),
            None => Err(refused("invalid", "invalid API key")),
        }
    }

    /// The caller of an event stream opened with a ticket instead of a header.
    pub fn ticket_caller(&self, ticket: &str, job_id: &str) -> Result<Caller, ServiceError> {
        match self {
            Auth::Open => Ok(Caller::Open),
            Auth::Keys(k) => k.verify_ticket(ticket, job_id).map(Caller::Key).ok_or_else(|| {
                refused(
                    "ticket",
                    "the event-stream ticket is invalid or has expired; ask for a new one",
                )
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "# planners\nplanner-a  0123456789abcdef0123\n\nmes-1 ffffffffffffffffffff-key\n";

    #[test]
    fn keys_authenticate_by_name_and_nothing_else_does() {
        let k = KeySet::parse("keys", FILE).unwrap();
        assert_eq!(k.authenticate("0123456789abcdef0123"), Some("planner-a"));
        assert_eq!(k.authenticate("ffffffffffffffffffff-key"), Some("mes-1"));
        assert_eq!(k.authenticate("0123456789abcdef012"), None);
        assert_eq!(k.authenticate(""), None);
        assert_eq!(k.names(), vec!["mes-1", "planner-a"]);
    }

    #[test]
    fn file_errors_name_the_line_not_the_key() {
        for (text, line) in [
            ("a 0123456789abcdef\nb short\n", 2),
            ("a 0123456789abcdef extra\n", 1),
            ("bad.name 0123456789abcdef\n", 1),
            ("a 0123456789abcdef\nb 0123456789abcdef\n", 2),
        ] {
            match KeySet::parse("f", text) {
                Err(KeysFileError::Line { line: l, message, .. }) => {
                    assert_eq!(l, line, "{text}");
                    assert!(!message.contains("0123456789abcdef"), "{message}");
                }
                other => panic!("{text}: {:?}", other.err()),
            }
        }
        assert!(matches!(
            KeySet::parse("f", "# none\n"),
            Err(KeysFileError::Empty { .. })
        ));
    }

    #[test]
    fn bearer_header_forms() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keys");
        std::fs::write(&path, FILE).unwrap();
        let auth = Auth::Keys(Arc::new(ApiKeys::load(&path).unwrap()));
        let caller = |h: Option<&str>| auth.caller(h.map(str::as_bytes));
        assert_eq!(
            caller(Some("Bearer 0123456789abcdef0123")).unwrap(),
            Caller::Key("planner-a".into())
        );
        assert_eq!(
            caller(Some("bearer   0123456789abcdef0123 ")).unwrap(),
            Caller::Key("planner-a".into())
        );
        for bad in [
            None,
            Some("0123456789abcdef0123"),
            Some("Basic 0123456789abcdef0123"),
            Some("Bearer nope"),
        ] {
            let e = caller(bad).unwrap_err();
            assert_eq!(e.code(), "unauthenticated");
            assert!(!e.message().contains("0123456789abcdef0123"));
        }
        assert_eq!(Auth::Open.caller(None).unwrap(), Caller::Open);
    }

    #[test]
    fn tickets_are_bound_to_job_owner_key_and_time() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keys");
        std::fs::write(&path, FILE).unwrap();
        let keys = ApiKeys::load(&path).unwrap();
        let (t, expires) = keys.ticket(&key_id(&keys, "0123456789abcdef0123"), "job-1").unwrap();
        let now = unix_now();
        assert!(
            (now + 299..=now + 300).contains(&expires),
            "five minutes by default: {expires} at {now}"
        );
        assert_eq!(keys.verify_ticket(&t, "job-1").as_deref(), Some("planner-a"));
        // `--ticket-ttl` sets the lifetime, in whole seconds and at least one.
        let short = ApiKeys::load(&path)
            .unwrap()
            .with_ticket_ttl(Duration::from_millis(2500));
        let (_, e2) = short.ticket(&key_id(&short, "0123456789abcdef0123"), "job-1").unwrap();
        assert!((now + 1..=now + 3).contains(&e2), "{e2} at {now}");
        let shortest = ApiKeys::load(&path).unwrap().with_ticket_ttl(Duration::ZERO);
        let (_, e3) = shortest
            .ticket(&key_id(&shortest, "0123456789abcdef0123"), "job-1")
            .unwrap();
        assert!(
            e3 > now.saturating_sub(1),
            "a zero lifetime is raised to a second: {e3} at {now}"
        );
        assert_eq!(keys.verify_ticket(&t, "job-2"), None);
        // Tampering with the owner or the expiry breaks the MAC.
        let forged = t.replacen("planner-a", "mes-1", 1);
        assert_eq!(keys.verify_ticket(&forged, "job-1"), None);
        let parts: Vec<&str> = t.split('.').collect();
        let later = format!(
            "v1.{}.{}.{}",
            parts[1],
            parts[2].parse::<u64>().unwrap() + 1000,
            parts[3]
        );
        assert_eq!(keys.verify_ticket(&later, "job-1"), None);
        // An expired one (correctly signed) is refused.
        let e = keys.keys();
        let secret = &e.entries[0].ticket_secret;
        let past = unix_now() - 1;
        let mac = KeySet::ticket_mac(secret, "job-1", "planner-a", past)
            .finalize()
            .into_bytes();
        assert_eq!(
            keys.verify_ticket(&format!("v1.planner-a.{past}.{}", hex::encode(mac)), "job-1"),
            None
        );
        // Removing the key revokes its tickets.
        std::fs::write(&path, "mes-1 ffffffffffffffffffff-key\n").unwrap();
        assert!(keys.reload().unwrap());
        assert_eq!(keys.verify_ticket(&t, "job-1"), None);
    }

    fn key_id(keys: &ApiKeys, key: &str) -> KeyId {
        KeyId(keys.keys().find(key).expect("a listed key").digest)
    }

    #[test]
    fn a_ticket_lives_exactly_as_long_as_the_key_that_asked_for_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keys");
        let (ka, ka2, kb) = (
            "alice-old-key-0000000000",
            "alice-new-key-1111111111",
            "bob-key-22222222222222",
        );
        std::fs::write(&path, format!("alice {ka}\nalice {ka2}\nbob {kb}\n")).unwrap();
        let keys = ApiKeys::load(&path).unwrap();
        let (old, _) = keys.ticket(&key_id(&keys, ka), "job-1").unwrap();
        let (new, _) = keys.ticket(&key_id(&keys, ka2), "job-1").unwrap();
        let (bob, _) = keys.ticket(&key_id(&keys, kb), "job-1").unwrap();
        // Signed with different secrets: the MACs differ though job, name and expiry may not.
        assert_ne!(old.rsplit('.').next(), new.rsplit('.').next());
        for t in [&old, &new] {
            assert_eq!(keys.verify_ticket(t, "job-1").as_deref(), Some("alice"));
        }
        // Bob's key cannot sign for alice: his MAC under alice's name does not verify.
        let as_alice = bob.replacen("v1.bob.", "v1.alice.", 1);
        assert_eq!(keys.verify_ticket(&as_alice, "job-1"), None);
        // Rotation: the old key's line goes; the new key's ticket lives on, the old key's dies.
        std::fs::write(&path, format!("alice {ka2}\nbob {kb}\n")).unwrap();
        assert!(keys.reload().unwrap());
        assert_eq!(keys.verify_ticket(&new, "job-1").as_deref(), Some("alice"));
        assert_eq!(keys.verify_ticket(&old, "job-1"), None);
        assert_eq!(keys.verify_ticket(&bob, "job-1").as_deref(), Some("bob"));
        // A removed key signs nothing more.
        let gone = KeyId(digest(b"taskplace-api-key\0", ka.as_bytes()));
        assert_eq!(keys.ticket(&gone, "job-1"), None);
    }

    #[test]
    fn a_broken_file_keeps_the_previous_keys() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keys");
        std::fs::write(&path, FILE).unwrap();
        let keys = ApiKeys::load(&path).unwrap();
        assert!(!keys.reload().unwrap());
        std::fs::write(&path, "garbage\n").unwrap();
        assert!(keys.reload().is_err());
        assert_eq!(keys.keys().authenticate("0123456789abcdef0123"), Some("planner-a"));
    }
}
