//! When and how long to wait before retrying a chat completion, following OpenAI's own SDKs:
//! retry 408, 409, 429 and 5xx (and connection errors), unless the server says `x-should-retry:
//! false`; wait what `retry-after-ms` or `retry-after` asks when it is between 0 and 60 s, otherwise
//! 0.5 s doubling per retry up to 8 s, with up to 25 % jitter taken off. A 429 whose error code is
//! `insufficient_quota` is never retried: the quota will not come back within a call.
//!
//! Pure functions of the response; the client decides whether the wait still fits its deadline.

use std::time::{Duration, SystemTime};

use reqwest::header::HeaderMap;

const INITIAL_RETRY_DELAY: Duration = Duration::from_millis(500);
const MAX_RETRY_DELAY: Duration = Duration::from_secs(8);
/// A server asking for longer than this is ignored in favour of the backoff, as the SDKs do.
const MAX_HONOURED_RETRY_AFTER: Duration = Duration::from_secs(60);

/// Whether a response with this status and headers should be retried.
pub fn should_retry(status: u16, headers: &HeaderMap) -> bool {
    match headers.get("x-should-retry").and_then(|v| v.to_str().ok()) {
        Some("true") => return true,
        Some("false") => return false,
        _ => {}
    }
    matches!(status, 408 | 409 | 429) || status >= 500
}

/// True when an error body says the account is out of quota (`error.code` or `error.type`).
pub fn is_insufficient_quota(body: &serde_json::Value) -> bool {
    let err = &body["error"];
    err["code"] == "insufficient_quota" || err["type"] == "insufficient_quota"
}

/// What the server asked for: `retry-after-ms` (milliseconds), else `retry-after` (seconds or an
/// HTTP date), when it lies in (0, 60 s].
pub fn server_retry_after(headers: &HeaderMap) -> Option<Duration> {
    let text = |name: &str| headers.get(name).and_then(|v| v.to_str().ok()).map(str::trim);
    let asked = if let Some(ms) = text("retry-after-ms").and_then(|v| v.parse::<f64>().ok()) {
        Some(ms / 1000.0)
    } else if let Some(v) = text("retry-after") {
        v.parse::<f64>().ok().or_else(|| seconds_until_http_date(v))
    } else {
        None
    }?;
    if asked.is_finite() && asked > 0.0 && asked <= MAX_HONOURED_RETRY_AFTER.as_secs_f64() {
        Some(Duration::from_secs_f64(asked))
    } else {
        None
    }
}

/// The wait before retry number `retry` (0 for the first retry): the server's ask if any, else
/// exponential backoff scaled by `jitter` in [0, 1) (1 - 0.25 * jitter).
pub fn retry_delay(retry: u32, headers: Option<&HeaderMap>, jitter: f64) -> Duration {
    if let Some(asked) = headers.and_then(server_retry_after) {
        return asked;
    }
    let base = INITIAL_RETRY_DELAY.as_secs_f64() * 2f64.powi(retry.min(16) as i32);
    let capped = base.min(MAX_RETRY_DELAY.as_secs_f64());
    Duration::from_secs_f64(capped * (1.0 - 0.25 * jitter.clamp(0.0, 1.0)))
}

/// Seconds from now until an IMF-fixdate such as `Wed, 21 Oct 2015 07:28:00 GMT`.
fn seconds_until_http_date(v: &str) -> Option<f64> {
    let parts: Vec<&str> = v.split_whitespace().collect();
    let [_, day, month, year, time, "GMT"] = parts.as_slice() else { return None };
    let month = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"]
        .iter()
        .position(|m| m == month)? as i64
        + 1;
    let (day, year): (i64, i64) = (day.parse().ok()?, year.parse().ok()?);
    let hms: Vec<i64> = time.split(':').map(|p| p.parse().ok()).collect::<Option<_>>()?;
    let [h, m, s] = hms.as_slice() else { return None };
    let at = days_from_civil(year, month, day) * 86_400 + h * 3600 + m * 60 + s;
    let now = SystemTime::now().duration_since(SystemTime::UNIX_EPOCH).ok()?.as_secs_f64();
    Some(at as f64 - now)
}

/// Days since 1970-01-01 of a proleptic Gregorian date (Howard Hinnant's algorithm).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

#[cfg(test)]
mod tests {
    use super::*;
    use reqwest::header::HeaderValue;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn retryable_statuses_match_the_sdk() {
        let none = HeaderMap::new();
        for s in [408, 409, 429, 500, 502, 503] {
            assert!(should_retry(s, &none), "{s}");
        }
        for s in [400, 401, 403, 404, 422] {
            assert!(!should_retry(s, &none), "{s}");
        }
        assert!(!should_retry(500, &headers(&[("x-should-retry", "false")])));
        assert!(should_retry(400, &headers(&[("x-should-retry", "true")])));
    }

    #[test]
    fn retry_after_ms_wins_over_retry_after() {
        let h = headers(&[("retry-after-ms", "150"), ("retry-after", "7")]);
        assert_eq!(server_retry_after(&h), Some(Duration::from_millis(150)));
        let h = headers(&[("retry-after", "2")]);
        assert_eq!(server_retry_after(&h), Some(Duration::from_secs(2)));
        assert_eq!(server_retry_after(&headers(&[("retry-after", "600")])), None);
    }

    #[test]
    fn an_http_date_in_the_past_is_not_honoured() {
        let h = headers(&[("retry-after", "Wed, 21 Oct 2015 07:28:00 GMT")]);
        assert_eq!(server_retry_after(&h), None);
        assert_eq!(days_from_civil(1970, 1, 1), 0);
        assert_eq!(days_from_civil(2000, 3, 1), 11_017);
    }

    #[test]
    fn backoff_doubles_from_half_a_second_and_caps_at_eight() {
        assert_eq!(retry_delay(0, None, 0.0), Duration::from_millis(500));
        assert_eq!(retry_delay(1, None, 0.0), Duration::from_secs(1));
        assert_eq!(retry_delay(10, None, 0.0), Duration::from_secs(8));
        assert_eq!(retry_delay(0, None, 1.0), Duration::from_millis(375));
    }

    #[test]
    fn quota_errors_are_recognised_by_code_or_type() {
        let body = serde_json::json!({"error": {"code": "insufficient_quota", "message": "x"}});
        assert!(is_insufficient_quota(&body));
        let body = serde_json::json!({"error": {"type": "insufficient_quota"}});
        assert!(is_insufficient_quota(&body));
        let body = serde_json::json!({"error": {"code": "rate_limit_exceeded"}});
        assert!(!is_insufficient_quota(&body));
    }
}
