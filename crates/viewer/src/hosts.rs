//! Who may open the WebSocket: the defence against cross-site WebSocket hijacking and DNS rebinding.
//!
//! A page the user visits in the same browser can open `ws://127.0.0.1:8080/ws` (browsers do not apply the
//! same-origin policy to WebSockets), and a rebinding DNS name (`evil.example` resolving to 127.0.0.1) reaches
//! the server under a foreign `Host`. So the upgrade is refused with 403 unless
//!
//! 1. the `Host` header names this server: an IP literal (a rebinding attack needs a DNS name, so an address
//!    cannot be forged this way), `localhost`, or a name allowed with `view --allow-host NAME`; and
//! 2. the `Origin` header, which every browser sends with a WebSocket upgrade, is the viewer's own page:
//!    `http://` followed by exactly the `Host` header (same name, same port). Clients that are not browsers send
//!    no `Origin`; they cannot be driven by a web page, so its absence is accepted.
//!
//! # Invariants
//! Names are compared in ASCII lower case; a port in `Host` is kept for the `Origin` comparison and ignored for
//! the name check.

use axum::http::{header, HeaderMap};

/// The host names the viewer answers besides IP literals.
#[derive(Clone, Debug)]
pub struct Hosts {
    names: Vec<String>,
}

impl Default for Hosts {
    fn default() -> Self {
        Self::loopback()
    }
}

impl Hosts {
    /// Loopback only: `localhost` and IP literals.
    pub fn loopback() -> Self {
        Self {
            names: vec!["localhost".into()],
        }
    }

    /// Also answers `name` (a DNS name under which the user serves the viewer, e.g. `ws-12.hospital.lan`).
    pub fn allow(mut self, name: &str) -> Self {
        self.names
            .push(name.trim_end_matches('.').to_ascii_lowercase());
        self
    }

    /// Whether a `Host` header value (`name[:port]`, `[v6][:port]`) names this server.
    pub fn host_allowed(&self, host: &str) -> bool {
        let name = host_name(host).to_ascii_lowercase();
        let name = name.trim_end_matches('.');
        if name.is_empty() {
            return false;
        }
        name.parse::<std::net::IpAddr>().is_ok()
            || name
                .strip_prefix('[')
                .and_then(|n| n.strip_suffix(']'))
                .is_some_and(|n| n.parse::<std::net::Ipv6Addr>().is_ok())
            || self.names.iter().any(|n| n == name)
    }

    /// Checks an upgrade request's headers; the error says why it is refused.
    pub fn check(&self, headers: &HeaderMap) -> Result<(), String> {
        let host = match headers.get(header::HOST).map(|h| h.to_str()) {
            Some(Ok(h)) => h.trim(),
            Some(Err(_)) => return Err("the Host header is not text".into()),
            None => return Err("no Host header".into()),
        };
        if !self.host_allowed(host) {
            return Err(format!(
                "Host `{host}` is not a name this viewer is served on (use an IP address, localhost, or \
                 start it with --allow-host NAME)"
            ));
        }
        match headers.get(header::ORIGIN).map(|o| o.to_str()) {
            None => Ok(()),
            Some(Ok(origin)) if origin.eq_ignore_ascii_case(&format!("http://{host}")) => Ok(()),
            Some(Ok(origin)) => Err(format!(
                "Origin `{origin}` is not this viewer's page (http://{host}): another web site may not drive it"
            )),
            Some(Err(_)) => Err("the Origin header is not text".into()),
        }
    }
}

/// The name part of a `Host` value: `[::1]:8080` → `[::1]`, `localhost:8080` → `localhost`.
fn host_name(host: &str) -> &str {
    if host.starts_with('[') {
        match host.find(']') {
            Some(end) => &host[..=end],
            None => host,
        }
    } else {
        host.rsplit_once(':').map_or(host, |(n, _)| n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn headers(host: Option<&str>, origin: Option<&str>) -> HeaderMap {
        let mut h = HeaderMap::new();
        if let Some(v) = host {
            h.insert(header::HOST, HeaderValue::from_str(v).unwrap());
        }
        if let Some(v) = origin {
            h.insert(header::ORIGIN, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn issue12_own_page_and_plain_clients_are_accepted() {
        let hosts = Hosts::loopback();
        for (host, origin) in [
            ("127.0.0.1:8080", Some("http://127.0.0.1:8080")),
            ("localhost:8080", Some("http://LOCALHOST:8080")),
            ("[::1]:8080", Some("http://[::1]:8080")),
            ("192.168.1.5:8080", Some("http://192.168.1.5:8080")),
            ("127.0.0.1:8080", None),
            ("localhost", None),
        ] {
            assert_eq!(
                hosts.check(&headers(Some(host), origin)),
                Ok(()),
                "{host} {origin:?}"
            );
        }
        let named = Hosts::loopback().allow("viewer.hospital.lan");
        assert_eq!(
            named.check(&headers(
                Some("viewer.hospital.lan:9000"),
                Some("http://viewer.hospital.lan:9000")
            )),
            Ok(())
        );
    }

    #[test]
    fn issue12_foreign_origins_and_rebound_hosts_are_refused() {
        let hosts = Hosts::loopback();
        for (host, origin) in [
            // Another web site in the same browser.
            (Some("127.0.0.1:8080"), Some("http://evil.example")),
            (Some("127.0.0.1:8080"), Some("null")),
            // Same name, other port: another local web server's page.
            (Some("localhost:8080"), Some("http://localhost:3000")),
            (Some("localhost:8080"), Some("https://localhost:8080")),
            // DNS rebinding: a foreign name resolving to loopback.
            (Some("evil.example:8080"), Some("http://evil.example:8080")),
            (Some("evil.example:8080"), None),
            (Some("localhost.evil.example"), None),
            (Some(""), None),
            (None, None),
        ] {
            assert!(
                hosts.check(&headers(host, origin)).is_err(),
                "{host:?} {origin:?}"
            );
        }
    }
}
