//! Typed values on the command line, parsed once by clap: durations (`30s`, `1m 30s`,
//! `500ms`, or a plain number in the flag's own unit, as the flags always took), the
//! server's URL (http or https) and `on`/`off`.

use std::time::Duration;

/// A duration whose plain numbers are seconds: `30`, `2.5`, `30s`, `1m 30s`, `500ms`.
pub(crate) fn seconds(text: &str) -> Result<Duration, String> {
    duration(text, 1.0, "seconds")
}

/// A duration whose plain numbers are milliseconds: `500`, `500ms`, `2s`.
pub(crate) fn millis(text: &str) -> Result<Duration, String> {
    duration(text, 1e-3, "milliseconds")
}

/// A plain number (times `unit_s` seconds, `unit` its name) or a humantime duration.
fn duration(text: &str, unit_s: f64, unit: &str) -> Result<Duration, String> {
    let text = text.trim();
    match text.parse::<f64>() {
        Ok(n) => Duration::try_from_secs_f64(n * unit_s).map_err(|_| {
            format!("a duration is 0 or more {unit} (or such as 30s, 1m 30s, 500ms), not {n}")
        }),
        Err(_) => humantime::parse_duration(text)
            .map_err(|e| format!("{e}: expected a duration such as 30s, 1m 30s or 500ms")),
    }
}

/// The server's base URL: http or https, with a host.
pub(crate) fn server_url(text: &str) -> Result<reqwest::Url, String> {
    let expected = "expected a URL such as http://127.0.0.1:8080";
    let url = reqwest::Url::parse(text).map_err(|e| format!("{e}: {expected}"))?;
    if !matches!(url.scheme(), "http" | "https") {
        return Err(format!(
            "the scheme `{}` is not http or https: {expected}",
            url.scheme()
        ));
    }
    if url.host_str().is_none_or(str::is_empty) {
        return Err(format!("no host: {expected}"));
    }
    Ok(url)
}

/// Whether `url`'s host is this machine: `localhost`, 127.0.0.0/8 or `::1`.
pub(crate) fn is_loopback(url: &reqwest::Url) -> bool {
    let host = url.host_str().unwrap_or_default();
    host.eq_ignore_ascii_case("localhost")
        || host
            .trim_matches(['[', ']'])
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// `on` or `off`.
pub(crate) fn on_off(s: &str) -> Result<bool, String> {
    match s {
        "on" => Ok(true),
        "off" => Ok(false),
        _ => Err(format!("`{s}`: say on or off")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plain_number_is_in_the_flags_own_unit() {
        assert_eq!(seconds("30"), Ok(Duration::from_secs(30)));
        assert_eq!(seconds("2.5"), Ok(Duration::from_millis(2500)));
        assert_eq!(millis("500"), Ok(Duration::from_millis(500)));
        assert_eq!(millis("0"), Ok(Duration::ZERO));
    }

    #[test]
    fn a_duration_with_units_means_what_it_says_whatever_the_flag() {
        assert_eq!(seconds("30s"), Ok(Duration::from_secs(30)));
        assert_eq!(seconds("1m 30s"), Ok(Duration::from_secs(90)));
        assert_eq!(seconds("250ms"), Ok(Duration::from_millis(250)));
        assert_eq!(millis("2s"), Ok(Duration::from_secs(2)));
    }

    #[test]
    fn a_negative_or_unitless_nonsense_duration_is_refused_with_an_example() {
        for bad in ["-1", "NaN", "inf", "soon", "30 parsecs", ""] {
            let e = seconds(bad).unwrap_err();
            assert!(e.contains("such as 30s"), "{bad}: {e}");
        }
    }

    #[test]
    fn loopback_is_localhost_127_slash_8_and_ipv6_one() {
        for (url, is) in [
            ("http://127.0.0.1:8080", true),
            ("http://127.9.9.9", true),
            ("http://localhost:1", true),
            ("http://[::1]:8080", true),
            ("http://10.0.0.1:8080", false),
            ("http://server:8080", false),
            ("http://localhost.example.com", false),
        ] {
            assert_eq!(is_loopback(&server_url(url).unwrap()), is, "{url}");
        }
    }

    #[test]
    fn the_server_is_an_http_or_https_url_with_a_host() {
        let url = server_url("http://127.0.0.1:8080").unwrap();
        assert_eq!(url.as_str(), "http://127.0.0.1:8080/");
        assert!(server_url("https://strider.example/base/").is_ok());
        for bad in [
            "127.0.0.1:8080",
            "ftp://host",
            "file:///tmp/x",
            "http://",
            "nonsense",
        ] {
            let e = server_url(bad).unwrap_err();
            assert!(e.contains("expected a URL such as http://"), "{bad}: {e}");
        }
    }

    #[test]
    fn on_and_off_are_the_only_words_for_a_switch() {
        assert_eq!(on_off("on"), Ok(true));
        assert_eq!(on_off("off"), Ok(false));
        assert!(on_off("yes").is_err());
    }
}
