//! Bearer tokens: issued once, stored hashed, checked on every call.
//!
//! A token is `dyad_` followed by 64 hex digits (256 bits from the operating system's random
//! source, through UUID v4). The store keeps only its SHA-256, with the role and a label
//! (a pseudonymous staff id, written into audit logs as the actor). The file is
//! `DATA_DIR/tokens.tsv`, one token per line, readable by its owner only; a running service
//! rereads it when it changes, so a token created with `dyad token create` works at once, and
//! one removed from the file (`dyad token revoke`) stops working within [`RECHECK`] (0.1 s):
//! a check looks at the file's size and time only when the last look is older than that, or
//! when the token is not one it knows.
//!
//! The platform's own processes (the gateway calling records, assessment reading scores) call
//! each other with the *service token*: a secret shared through a file (`DATA_DIR/service.token`
//! or `DYAD_SERVICE_TOKEN_FILE`). A call that carries it may state on whose behalf it is made
//! (`x-dyad-role`, `x-dyad-actor`): the gateway has already checked that caller's own token.
//! A call with a user's token never may: the role and actor are the token's.

use std::collections::HashMap;
use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant, SystemTime};

use sha2::{Digest, Sha256};

use crate::Error;
use crate::auth::Role;

/// File name of the token store inside a data directory.
pub const TOKENS_FILE: &str = "tokens.tsv";
/// File name of the platform's service token inside a data directory.
pub const SERVICE_TOKEN_FILE: &str = "service.token";
/// Environment variable naming a file that holds the service token (overrides the data dir's).
pub const SERVICE_TOKEN_ENV: &str = "DYAD_SERVICE_TOKEN_FILE";
/// First line of the token store, naming its format.
const HEADER: &str = "# dyad tokens v1: id\trole\tlabel\tcreated_unix\tsha256";
const PREFIX: &str = "dyad_";
/// How long a token check trusts its last look at the token file. A check within this time
/// of the last look does not `stat` the file (a stat per call was most of the check's cost
/// under load), so a revoked token stops working within this time; an unknown token always
/// makes the check look again, so a new token works at once.
pub const RECHECK: Duration = Duration::from_millis(100);

/// A secret token. Its `Debug` and `Display` never show it.
#[derive(Clone, PartialEq, Eq)]
pub struct Secret(String);

impl Secret {
    /// A new random token.
    pub fn generate() -> Secret {
        let a = uuid::Uuid::new_v4();
        let b = uuid::Uuid::new_v4();
        let mut s = String::with_capacity(PREFIX.len() + 64);
        s.push_str(PREFIX);
        for byte in a.as_bytes().iter().chain(b.as_bytes()) {
            s.push_str(&format!("{byte:02x}"));
        }
        Secret(s)
    }

    /// Wraps a token read from a file, a header or the environment.
    pub fn new(token: impl Into<String>) -> Secret {
        Secret(token.into().trim().to_string())
    }

    /// The token itself, to send in an `authorization` header or print once.
    pub fn expose(&self) -> &str {
        &self.0
    }

    fn digest(&self) -> [u8; 32] {
        Sha256::digest(self.0.as_bytes()).into()
    }

    /// The public id of a token: the first 8 hex digits after the prefix (not secret: 32 of
    /// its 256 bits, enough to tell tokens apart in a listing).
    fn id(&self) -> String {
        self.0.chars().skip(PREFIX.len()).take(8).collect()
    }
}

impl fmt::Debug for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Secret(<redacted>)")
    }
}

/// One stored token: what it grants, never the token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    pub id: String,
    pub role: Role,
    pub label: String,
    pub created_unix: u64,
}

/// Who a verified token belongs to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Identity {
    /// A person's token: its role and label are the caller's.
    User(Entry),
    /// The platform's service token: the call states on whose behalf it is made.
    Service,
}

fn hex_digest(d: &[u8; 32]) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

fn parse_digest(s: &str) -> Option<[u8; 32]> {
    if s.len() != 64 {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(s.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

/// Reads the token file: digest -> entry. A missing file is an empty store.
fn read_file(path: &Path) -> Result<HashMap<[u8; 32], Entry>, Error> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(HashMap::new()),
        Err(e) => {
            return Err(Error::internal(format!(
                "cannot read {}: {e}",
                path.display()
            )));
        }
    };
    let mut map = HashMap::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = || {
            Error::internal(format!(
                "{} line {}: expected id, role, label, created_unix and sha256 separated by tabs",
                path.display(),
                n + 1
            ))
        };
        let f: Vec<&str> = line.split('\t').collect();
        let [id, role, label, created, digest] = f.as_slice() else {
            return Err(bad());
        };
        let role = Role::parse(role).ok_or_else(bad)?;
        let digest = parse_digest(digest).ok_or_else(bad)?;
        let created_unix = created.parse().map_err(|_| bad())?;
        map.insert(
            digest,
            Entry {
                id: id.to_string(),
                role,
                label: label.to_string(),
                created_unix,
            },
        );
    }
    Ok(map)
}

/// Writes `contents` to `path` through a temporary file and a rename, owner-only on Unix.
fn write_private(path: &Path, contents: &str) -> Result<(), Error> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir)
        .map_err(|e| Error::internal(format!("cannot create {}: {e}", dir.display())))?;
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    let write = || -> std::io::Result<()> {
        let mut f = opts.open(&tmp)?;
        f.write_all(contents.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| Error::internal(format!("cannot write {}: {e}", path.display())))
}

/// Adds a token for `role` with `label` to the store in `data_dir` and returns it: the only
/// time the token exists outside its holder's hands.
pub fn create(data_dir: &Path, role: Role, label: &str) -> Result<(Secret, Entry), Error> {
    crate::validate::client_id("label", label)?;
    let path = data_dir.join(TOKENS_FILE);
    let mut text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => format!("{HEADER}\n"),
        Err(e) => {
            return Err(Error::internal(format!(
                "cannot read {}: {e}",
                path.display()
            )));
        }
    };
    // Refuse to add to a file this code cannot read back.
    read_file(&path)?;
    let secret = Secret::generate();
    let created_unix = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let entry = Entry {
        id: secret.id(),
        role,
        label: label.to_string(),
        created_unix,
    };
    if !text.ends_with('\n') {
        text.push('\n');
    }
    text.push_str(&format!(
        "{}\t{}\t{}\t{}\t{}\n",
        entry.id,
        role.as_str(),
        entry.label,
        created_unix,
        hex_digest(&secret.digest())
    ));
    write_private(&path, &text)?;
    Ok((secret, entry))
}

/// Removes the token with public id `id` from the store; false when there was none.
pub fn revoke(data_dir: &Path, id: &str) -> Result<bool, Error> {
    let path = data_dir.join(TOKENS_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => return Err(Error::internal(e)),
    };
    let mut found = false;
    let kept: String = text
        .lines()
        .filter(|l| {
            let hit = !l.starts_with('#') && l.split('\t').next() == Some(id);
            found |= hit;
            !hit
        })
        .map(|l| format!("{l}\n"))
        .collect();
    if found {
        write_private(&path, &kept)?;
    }
    Ok(found)
}

/// The tokens of a store, for `dyad token list` (ids, roles, labels; never the tokens).
pub fn list(data_dir: &Path) -> Result<Vec<Entry>, Error> {
    let mut v: Vec<Entry> = read_file(&data_dir.join(TOKENS_FILE))?
        .into_values()
        .collect();
    v.sort_by(|a, b| (a.created_unix, &a.id).cmp(&(b.created_unix, &b.id)));
    Ok(v)
}

/// The token kept in `data_dir/file_name` for local use (`dyad up`, `dyad demo`): read back
/// when the file holds a token the store still knows, otherwise a new one for `role` and
/// `label` is created and written there, readable by its owner only.
pub fn local_token(
    data_dir: &Path,
    file_name: &str,
    role: Role,
    label: &str,
) -> Result<(PathBuf, Secret), Error> {
    let path = data_dir.join(file_name);
    if let Ok(text) = std::fs::read_to_string(&path) {
        let secret = Secret::new(text);
        let known = read_file(&data_dir.join(TOKENS_FILE))?.contains_key(&secret.digest());
        if known {
            return Ok((path, secret));
        }
    }
    let (secret, _) = create(data_dir, role, label)?;
    write_private(&path, &format!("{}\n", secret.expose()))?;
    Ok((path, secret))
}

/// A service's view of the token store: verifies tokens, rereading the file when it changes.
pub struct TokenStore {
    path: PathBuf,
    service: Secret,
    loaded: Mutex<Loaded>,
}

struct Loaded {
    modified: Option<SystemTime>,
    len: u64,
    map: HashMap<[u8; 32], Entry>,
    /// When the file's size and time were last looked at.
    looked: Instant,
}

impl Loaded {
    /// Looks at the file at `path` and rereads it when its size or time changed.
    fn refresh(&mut self, path: &Path) {
        self.looked = Instant::now();
        let (modified, len) = stamp(path);
        if modified == self.modified && len == self.len {
            return;
        }
        match read_file(path) {
            Ok(map) => {
                self.modified = modified;
                self.len = len;
                self.map = map;
            }
            // A half-written or hand-broken file: keep what was last read, and say so.
            Err(e) => {
                tracing::warn!(error = %e, "token store unreadable; keeping the last one read")
            }
        }
    }
}

impl fmt::Debug for TokenStore {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("TokenStore")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl TokenStore {
    /// The store of `data_dir`, accepting `service` as the platform's service token.
    pub fn open(data_dir: &Path, service: Secret) -> Result<TokenStore, Error> {
        let path = data_dir.join(TOKENS_FILE);
        let map = read_file(&path)?;
        let (modified, len) = stamp(&path);
        Ok(TokenStore {
            path,
            service,
            loaded: Mutex::new(Loaded {
                modified,
                len,
                map,
                looked: Instant::now(),
            }),
        })
    }

    /// Who `token` belongs to; `None` when it is unknown or revoked.
    pub fn verify(&self, token: &str) -> Option<Identity> {
        let token = Secret::new(token);
        if constant_time_eq(token.expose().as_bytes(), self.service.expose().as_bytes()) {
            return Some(Identity::Service);
        }
        let digest = token.digest();
        let mut loaded = self.loaded.lock().unwrap_or_else(|p| p.into_inner());
        let recent = loaded.looked.elapsed() < RECHECK;
        if !recent {
            loaded.refresh(&self.path);
        }
        if let Some(entry) = loaded.map.get(&digest) {
            return Some(Identity::User(entry.clone()));
        }
        // Unknown as of a recent look: perhaps created since.
        if recent {
            loaded.refresh(&self.path);
        }
        loaded.map.get(&digest).cloned().map(Identity::User)
    }
}

fn stamp(path: &Path) -> (Option<SystemTime>, u64) {
    match std::fs::metadata(path) {
        Ok(m) => (m.modified().ok(), m.len()),
        Err(_) => (None, 0),
    }
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

static PROCESS_SERVICE_TOKEN: OnceLock<Secret> = OnceLock::new();

/// The service token this process calls other services with, and accepts from them.
///
/// Set once by [`init_service_token`]; a process that never sets it (an in-process test
/// platform) gets a random one that lives only in memory.
pub fn service_token() -> &'static Secret {
    PROCESS_SERVICE_TOKEN.get_or_init(Secret::generate)
}

/// Loads the service token from `DYAD_SERVICE_TOKEN_FILE`, else from
/// `data_dir/service.token`, creating that file (owner-only) when it does not exist, so that
/// services started as separate processes on one data directory trust each other. Call it
/// before any service starts; a second call keeps the first token.
pub fn init_service_token(data_dir: &Path) -> Result<&'static Secret, Error> {
    if let Some(s) = PROCESS_SERVICE_TOKEN.get() {
        return Ok(s);
    }
    let path = match std::env::var_os(SERVICE_TOKEN_ENV) {
        Some(p) => PathBuf::from(p),
        None => data_dir.join(SERVICE_TOKEN_FILE),
    };
    let secret = match std::fs::read_to_string(&path) {
        Ok(t) if !t.trim().is_empty() => Secret::new(t),
        Ok(_) => {
            return Err(Error::FailedPrecondition(format!(
                "service token file {} is empty",
                path.display()
            )));
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let s = Secret::generate();
            write_private(&path, &format!("{}\n", s.expose()))?;
            s
        }
        Err(e) => {
            return Err(Error::internal(format!(
                "cannot read {}: {e}",
                path.display()
            )));
        }
    };
    Ok(PROCESS_SERVICE_TOKEN.get_or_init(|| secret))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn created_tokens_verify_and_revoked_ones_do_not() {
        let dir = tempfile::tempdir().unwrap();
        let store = TokenStore::open(dir.path(), Secret::generate()).unwrap();
        let (tok, entry) = create(dir.path(), Role::Researcher, "staff-7").unwrap();
        assert!(tok.expose().starts_with("dyad_") && tok.expose().len() == 69);
        assert_eq!(
            store.verify(tok.expose()),
            Some(Identity::User(entry.clone()))
        );
        assert_eq!(store.verify("dyad_0000"), None);
        // The file holds the digest, never the token.
        let text = std::fs::read_to_string(dir.path().join(TOKENS_FILE)).unwrap();
        assert!(!text.contains(tok.expose()));
        assert!(text.contains(&hex_digest(&tok.digest())));
        assert_eq!(list(dir.path()).unwrap(), vec![entry.clone()]);
        assert!(revoke(dir.path(), &entry.id).unwrap());
        // Refused once the last look at the file is older than RECHECK.
        std::thread::sleep(RECHECK + Duration::from_millis(20));
        assert_eq!(store.verify(tok.expose()), None);
        assert!(!revoke(dir.path(), &entry.id).unwrap());
    }

    #[test]
    fn a_new_token_works_at_once_and_a_revoked_one_stops_within_the_recheck_time() {
        let dir = tempfile::tempdir().unwrap();
        let store = TokenStore::open(dir.path(), Secret::generate()).unwrap();
        let (a, entry_a) = create(dir.path(), Role::Clinician, "staff-a").unwrap();
        assert!(store.verify(a.expose()).is_some());
        // Created right after a check (within RECHECK of its look): known at once, because
        // an unknown token makes the check look again.
        let (b, entry_b) = create(dir.path(), Role::Admin, "staff-b").unwrap();
        assert_eq!(store.verify(b.expose()), Some(Identity::User(entry_b)));
        assert!(revoke(dir.path(), &entry_a.id).unwrap());
        let revoked = Instant::now();
        // Polled until refused: that must come within RECHECK of the revocation (plus this
        // machine's scheduling slack), never later.
        while store.verify(a.expose()).is_some() {
            assert!(
                revoked.elapsed() < RECHECK + Duration::from_millis(500),
                "a revoked token still verified {:?} after its revocation",
                revoked.elapsed()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(store.verify(b.expose()).is_some());
    }

    #[test]
    fn a_local_token_is_kept_until_revoked() {
        let dir = tempfile::tempdir().unwrap();
        let (p, a) = local_token(dir.path(), "local.token", Role::Admin, "local-admin").unwrap();
        let (_, b) = local_token(dir.path(), "local.token", Role::Admin, "local-admin").unwrap();
        assert_eq!(a, b);
        assert_eq!(std::fs::read_to_string(&p).unwrap().trim(), a.expose());
        let id = list(dir.path()).unwrap()[0].id.clone();
        revoke(dir.path(), &id).unwrap();
        let (_, c) = local_token(dir.path(), "local.token", Role::Admin, "local-admin").unwrap();
        assert_ne!(a, c);
    }

    #[test]
    fn the_service_token_verifies_as_the_service() {
        let dir = tempfile::tempdir().unwrap();
        let svc = Secret::generate();
        let store = TokenStore::open(dir.path(), svc.clone()).unwrap();
        assert_eq!(store.verify(svc.expose()), Some(Identity::Service));
        assert_eq!(format!("{svc:?}"), "Secret(<redacted>)");
    }

    #[test]
    fn bad_labels_and_broken_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        assert!(create(dir.path(), Role::Admin, "Jane Doe").is_err());
        std::fs::write(dir.path().join(TOKENS_FILE), "x\ty\n").unwrap();
        let e = TokenStore::open(dir.path(), Secret::generate()).unwrap_err();
        assert!(e.to_string().contains("line 1"), "{e}");
        assert!(create(dir.path(), Role::Admin, "a").is_err());
    }

    #[cfg(unix)]
    #[test]
    fn the_store_is_readable_by_its_owner_only() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        create(dir.path(), Role::Clinician, "c").unwrap();
        let mode = std::fs::metadata(dir.path().join(TOKENS_FILE))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o077, 0, "mode {mode:o}");
    }
}
