//! The API key: who may call `viewdex serve`, and where it may listen.

use std::net::SocketAddr;

use axum::http::{header, HeaderMap};

/// Whether `a` and `b` are equal, in time that depends on their lengths
/// only, not on where they first differ.
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let mut diff = (a.len() != b.len()) as u8;
    for i in 0..a.len().max(b.len()) {
        let x = a.get(i).copied().unwrap_or(0);
        let y = b.get(i).copied().unwrap_or(0);
        diff |= x ^ y;
    }
    // Keeps the compiler from turning the loop into an early exit.
    std::hint::black_box(diff) == 0
}

/// The key a request presents: an `api-key` header, else
/// `Authorization: Bearer KEY`.
pub fn presented(headers: &HeaderMap) -> Option<&[u8]> {
    if let Some(v) = headers.get("api-key") {
        return Some(v.as_bytes());
    }
    let v = headers.get(header::AUTHORIZATION)?.as_bytes();
    let (scheme, rest) = v.split_at(v.iter().position(|&c| c == b' ')?);
    scheme
        .eq_ignore_ascii_case(b"bearer")
        .then(|| rest.trim_ascii())
}

/// Whether a request with `headers` may pass, given the server's key.
pub fn allowed(key: Option<&str>, headers: &HeaderMap) -> bool {
    match key {
        None => true,
        Some(k) => presented(headers).is_some_and(|p| constant_time_eq(p, k.as_bytes())),
    }
}

/// Refuses to listen on a non-loopback address without a key.
pub fn check_listen(addr: &SocketAddr, key: Option<&str>) -> Result<(), String> {
    if key.is_some_and(|k| k.trim().is_empty()) {
        return Err("the API key is empty".into());
    }
    if !addr.ip().is_loopback() && key.is_none() {
        return Err(format!(
            "refusing to listen on {addr} without an API key: anyone who can reach it could run queries. Pass --api-key KEY or set VIEWDEX_API_KEY (clients then send `api-key: KEY` or `Authorization: Bearer KEY`), or listen on 127.0.0.1"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_compare_whole() {
        assert!(constant_time_eq(b"secret", b"secret"));
        assert!(!constant_time_eq(b"secret", b"secreT"));
        assert!(!constant_time_eq(b"secret", b"secret2"));
        assert!(!constant_time_eq(b"", b"x"));
        assert!(constant_time_eq(b"", b""));
    }

    #[test]
    fn headers_present_the_key() {
        let mut h = HeaderMap::new();
        assert!(allowed(None, &h));
        assert!(!allowed(Some("k1"), &h));
        h.insert(header::AUTHORIZATION, "Bearer k1".parse().unwrap());
        assert!(allowed(Some("k1"), &h));
        assert!(!allowed(Some("k2"), &h));
        h.insert(header::AUTHORIZATION, "Basic k1".parse().unwrap());
        assert!(!allowed(Some("k1"), &h));
        h.insert("api-key", "k1".parse().unwrap());
        assert!(allowed(Some("k1"), &h));
    }

    #[test]
    fn public_addresses_need_a_key() {
        let lo: SocketAddr = "127.0.0.1:0".parse().unwrap();
        let lo6: SocketAddr = "[::1]:80".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        assert!(check_listen(&lo, None).is_ok());
        assert!(check_listen(&lo6, None).is_ok());
        let e = check_listen(&any, None).unwrap_err();
        assert!(e.contains("0.0.0.0:8080") && e.contains("--api-key"), "{e}");
        assert!(check_listen(&any, Some("k")).is_ok());
        assert!(check_listen(&lo, Some(" ")).is_err());
    }
}
