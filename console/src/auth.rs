//! Who may use the console: anyone on a loopback address; on any other address only a request
//! carrying the token generated at start (`Authorization: Bearer TOKEN`, or `?token=TOKEN` for
//! the browser's own requests: an `EventSource` cannot set headers). The token is printed once to
//! stdout by the caller and never logged. On loopback the request's `Host` must name a loopback
//! host too: a page elsewhere whose name was rebound to 127.0.0.1 (DNS rebinding) sends its own
//! name and is refused.

use std::net::SocketAddr;

use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// Bytes of randomness in a token (64 hex digits).
const TOKEN_BYTES: usize = 32;

/// What a request needs to be served.
#[derive(Clone, PartialEq, Eq)]
pub enum Access {
    /// Loopback: no token.
    Open,
    /// Any other address: this token.
    Token(String),
}

impl std::fmt::Debug for Access {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Access::Open => f.write_str("Open"),
            // Never in a log line.
            Access::Token(_) => f.write_str("Token(..)"),
        }
    }
}

impl Access {
    /// Open on a loopback address, a fresh random token on any other.
    pub fn for_address(addr: &SocketAddr) -> Self {
        if addr.ip().is_loopback() {
            Access::Open
        } else {
            Access::Token(random_token())
        }
    }

    /// The token, if one is needed.
    pub fn token(&self) -> Option<&str> {
        match self {
            Access::Open => None,
            Access::Token(t) => Some(t),
        }
    }

    /// Whether a request with this `Authorization` header value and query string may pass.
    pub fn admits(&self, authorization: Option<&str>, query: Option<&str>) -> bool {
        let Access::Token(token) = self else {
            return true;
        };
        let from_header = authorization.and_then(|h| h.strip_prefix("Bearer "));
        let from_query =
            query.and_then(|q| q.split('&').find_map(|pair| pair.strip_prefix("token=")));
        [from_header, from_query]
            .into_iter()
            .flatten()
            .any(|given| same_secret(given.as_bytes(), token.as_bytes()))
    }
}

/// A fresh token from the operating system's generator.
fn random_token() -> String {
    use rand::RngCore;
    let mut bytes = [0u8; TOKEN_BYTES];
    rand::rngs::OsRng.fill_bytes(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Compares in time independent of where the first difference is.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Whether a `Host` header names a loopback host (`localhost`, `127.0.0.1`, `[::1]`, with or
/// without a port).
pub fn loopback_host(host: Option<&str>) -> bool {
    let Some(host) = host else {
        return false;
    };
    let name = if let Some(rest) = host.strip_prefix('[') {
        rest.split(']').next().unwrap_or_default()
    } else {
        host.rsplit_once(':').map_or(host, |(name, _)| name)
    };
    name.eq_ignore_ascii_case("localhost")
        || name
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// Middleware: refuses with 401 a request the access does not admit, and with 403 one to an
/// open (loopback) console whose `Host` is not a loopback name.
pub async fn require_token(State(access): State<Access>, request: Request, next: Next) -> Response {
    if access == Access::Open {
        let host = request
            .headers()
            .get(header::HOST)
            .and_then(|v| v.to_str().ok());
        if !loopback_host(host) {
            tracing::warn!(
                path = %request.uri().path(),
                "console request for another host name refused (DNS rebinding?)"
            );
            return (
                StatusCode::FORBIDDEN,
                "this console serves loopback names only (localhost, 127.0.0.1, [::1])",
            )
                .into_response();
        }
    }
    let authorization = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    if access.admits(authorization, request.uri().query()) {
        next.run(request).await
    } else {
        tracing::warn!(path = %request.uri().path(), "console request without a valid token refused");
        (
            StatusCode::UNAUTHORIZED,
            "this console is on a non-loopback address: add ?token=TOKEN (printed at start) \
             or an Authorization: Bearer header",
        )
            .into_response()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_is_open_and_other_addresses_need_the_token() {
        let open = Access::for_address(&"127.0.0.1:0".parse().unwrap());
        assert_eq!(open, Access::Open);
        assert!(open.admits(None, None));
        let guarded = Access::for_address(&"0.0.0.0:0".parse().unwrap());
        let token = guarded.token().unwrap().to_string();
        assert_eq!(token.len(), 2 * TOKEN_BYTES);
        assert!(!guarded.admits(None, None));
        assert!(!guarded.admits(Some("Bearer nope"), Some("token=nope")));
        assert!(guarded.admits(Some(&format!("Bearer {token}")), None));
        assert!(guarded.admits(None, Some(&format!("a=1&token={token}"))));
        assert!(!format!("{guarded:?}").contains(&token));
        let other = Access::for_address(&"0.0.0.0:0".parse().unwrap());
        assert_ne!(other.token(), guarded.token());
    }

    #[test]
    fn only_loopback_host_names_pass_the_open_console() {
        for host in [
            "127.0.0.1:8080",
            "localhost:8080",
            "LOCALHOST",
            "[::1]:8080",
            "127.0.0.2",
        ] {
            assert!(loopback_host(Some(host)), "{host}");
        }
        for host in [
            "evil.example:8080",
            "evil.example",
            "10.0.0.1:8080",
            "[2001:db8::1]:80",
        ] {
            assert!(!loopback_host(Some(host)), "{host}");
        }
        assert!(!loopback_host(None));
    }
}
