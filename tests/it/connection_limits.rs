//! The limits below HTTP, over real TCP: a client that opens a connection and never finishes its
//! headers is closed after `header_timeout_ms`, and connections beyond `max_connections` are closed
//! at once while the ones already open keep being served.

use crate::common;

use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Reads until the server closes the connection or `within` passes; returns what was read and
/// whether it closed.
async fn read_until_closed(stream: &mut TcpStream, within: Duration) -> (String, bool) {
    let mut got = Vec::new();
    let deadline = Instant::now() + within;
    let mut buf = [0u8; 1024];
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, stream.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return (String::from_utf8_lossy(&got).into_owned(), true),
            Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
            Err(_) => return (String::from_utf8_lossy(&got).into_owned(), false),
        }
    }
}

async fn healthz(addr: std::net::SocketAddr) -> String {
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: salm\r\nConnection: close\r\n\r\n").await.unwrap();
    read_until_closed(&mut s, Duration::from_secs(5)).await.0
}

#[tokio::test]
async fn a_client_that_never_finishes_its_headers_is_closed() {
    let t = common::start_with(|s| s.header_timeout_ms = 300).await;
    let mut slow = TcpStream::connect(t.server.addr).await.unwrap();
    slow.write_all(b"GET /healthz HTTP/1.1\r\nHost: sa").await.unwrap();
    let opened = Instant::now();
    let (_, closed) = read_until_closed(&mut slow, Duration::from_secs(5)).await;
    assert!(closed, "a half-sent request is not held open");
    let took = opened.elapsed();
    assert!(took >= Duration::from_millis(250) && took < Duration::from_secs(3), "closed after {took:?}");
    assert!(healthz(t.server.addr).await.starts_with("HTTP/1.1 200"), "others are still served");
    t.server.shutdown().await;
}

#[tokio::test]
async fn connections_beyond_the_cap_are_closed_and_the_open_ones_served() {
    let t = common::start_with(|s| s.max_connections = 2).await;
    let addr = t.server.addr;
    let mut first = TcpStream::connect(addr).await.unwrap();
    let second = TcpStream::connect(addr).await.unwrap();
    // Both accepted before the third arrives.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut third = TcpStream::connect(addr).await.unwrap();
    let (got, closed) = read_until_closed(&mut third, Duration::from_secs(2)).await;
    assert!(closed && got.is_empty(), "the third connection is closed unanswered: {got:?}");

    first.write_all(b"GET /healthz HTTP/1.1\r\nHost: salm\r\nConnection: close\r\n\r\n").await.unwrap();
    let (reply, _) = read_until_closed(&mut first, Duration::from_secs(5)).await;
    assert!(reply.starts_with("HTTP/1.1 200"), "an open connection is served: {reply:?}");

    drop(second);
    // Both slots free again once the server sees the closes.
    let mut answered = String::new();
    for _ in 0..50 {
        answered = healthz(addr).await;
        if answered.starts_with("HTTP/1.1 200") {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(answered.starts_with("HTTP/1.1 200"), "a new connection is served once one closed: {answered:?}");
    t.server.shutdown().await;
}
