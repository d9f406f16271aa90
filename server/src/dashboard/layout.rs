//! The page shell every dashboard page shares (head, navigation, the
//! stylesheet and script links), and the small formatting helpers pages
//! use: times, task states, kinds and notices.

use crate::types::{TaskKind, TaskState};
use maud::{DOCTYPE, Markup, PreEscaped, html};

/// The navigation entries: (path, label).
const NAV: &[(&str, &str)] = &[
    ("/", "Overview"),
    ("/tasks", "Tasks"),
    ("/models", "Models"),
    ("/objects", "Objects"),
    ("/cells", "Cells"),
];

/// Collects script errors and failed loads from the first moment, so a
/// test (or a curious user, in the console) can read `window.__errors`.
const ERROR_HOOK: &str = "window.__errors=[];\
window.addEventListener('error',function(e){window.__errors.push(String(e.message||(e.target&&(e.target.src||e.target.href))||'error'))},true);\
(function(){var o=console.error;console.error=function(){window.__errors.push(Array.prototype.join.call(arguments,' '));o.apply(console,arguments)}})();";

/// What a page needs beside its body: the title, which navigation entry
/// is current, and the CSRF token its forms carry (empty: no forms).
pub struct Shell<'a> {
    pub title: &'a str,
    pub nav: &'a str,
    pub csrf: &'a str,
    /// Whether the viewer signed in with a token (shows "sign out").
    pub signed_in: bool,
}

/// A whole page.
pub fn page(shell: &Shell<'_>, body: Markup) -> Markup {
    html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width, initial-scale=1";
                meta name="csrf-token" content=(shell.csrf);
                title { (shell.title) " · switchpush" }
                script { (PreEscaped(ERROR_HOOK)) }
                link rel="stylesheet" href=(concat!("/assets/dashboard.css?v=", env!("CARGO_PKG_VERSION")));
                script src=(concat!("/assets/dashboard.js?v=", env!("CARGO_PKG_VERSION"))) defer {}
            }
            body {
                header.top {
                    a.brand href="/" { "switchpush" }
                    nav {
                        @for (href, label) in NAV {
                            a href=(href) class=[(*href == shell.nav).then_some("current")] { (label) }
                        }
                    }
                    @if shell.signed_in {
                        form.signout method="post" action="/logout" {
                            input type="hidden" name="csrf" value=(shell.csrf);
                            button type="submit" { "Sign out" }
                        }
                    }
                }
                main { (body) }
                footer { "switchpush " (env!("CARGO_PKG_VERSION")) " · " a href="/api/v1/openapi.json" { "REST API" } }
            }
        }
    }
}

/// A hidden CSRF field for a form.
pub fn csrf_field(csrf: &str) -> Markup {
    html! { input type="hidden" name="csrf" value=(csrf); }
}

/// A Unix-millisecond time as UTC `YYYY-MM-DD HH:MM:SS` (empty for 0).
pub fn time(ms: i64) -> String {
    if ms <= 0 {
        return String::new();
    }
    let secs = ms.div_euclid(1000);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// How long ago `ms` was, from `now` (both Unix ms): `3 s ago`, `5 min ago`.
pub fn ago(ms: i64, now: i64) -> String {
    if ms <= 0 {
        return "never".into();
    }
    let s = (now - ms).max(0) / 1000;
    match s {
        0..=59 => format!("{s} s ago"),
        60..=3599 => format!("{} min ago", s / 60),
        3600..=86_399 => format!("{} h ago", s / 3600),
        _ => format!("{} d ago", s / 86_400),
    }
}

/// A task state's short name (`running`).
pub fn state_name(s: TaskState) -> &'static str {
    s.as_db()
}

/// A task kind's short name (`train`, `evaluate`, `live_episode`).
pub fn kind_name(k: TaskKind) -> &'static str {
    match k {
        TaskKind::Train => "train",
        TaskKind::Evaluate => "evaluate",
        TaskKind::LiveEpisode => "live_episode",
        TaskKind::Unspecified => "unspecified",
    }
}

/// A task state as a coloured badge; `data-state` carries the name for
/// scripts and tests.
pub fn state_badge(s: TaskState) -> Markup {
    let name = state_name(s);
    html! { span class={"badge state-" (name)} data-state=(name) { (name) } }
}

/// An error notice (a failed action, a refused request).
pub fn error_notice(message: &str) -> Markup {
    html! { p.notice.error role="alert" { (message) } }
}

/// A number with `digits` decimals, or an en dash when not finite.
pub fn num(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_are_civil_utc() {
        assert_eq!(time(0), "");
        assert_eq!(time(1), "1970-01-01 00:00:00");
        // 2026-12-18 16:40:44 UTC.
        assert_eq!(time(1_797_612_044_000), "2026-12-18 16:40:44");
        // A leap day.
        assert_eq!(time(951_782_400_000), "2000-02-29 00:00:00");
    }

    #[test]
    fn ages_round_down_to_their_unit() {
        assert_eq!(ago(0, 10), "never");
        assert_eq!(ago(1_000, 60_999), "59 s ago");
        assert_eq!(ago(1_000, 61_000), "1 min ago");
        assert_eq!(ago(1, 7_200_001), "2 h ago");
    }
}
