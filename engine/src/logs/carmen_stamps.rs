//! Repair of CARMEN `ipc_timestamp`s damaged by a `sec.usec` print:
//! microseconds under 100 000 lost their leading zeros and the log was
//! re-printed to six decimals, so 858.040413 reads 858.404130. This repairs
//! 3 655 of the 40 546 ODOM and FLASER stamps of the Freiburg intel log (a
//! tenth of all stamps have under 100 000 µs).
//!
//! A stamp printed to six decimals is changed only where it breaks the
//! log's time order and a reading with the lost zeros restored mends it,
//! and only until a stamp shows the log keeps its zeros (a tenth of a clean
//! log's fractions start with one; none of intel's does): a log in order,
//! and aces and mit-csail, pass unchanged. The damage puts a stamp *ahead*
//! of its neighbours, which only the next stamp shows; so a stamp that
//! could be so damaged (its microseconds end in 0) waits for the next one
//! that could not, whose time bounds it. The repaired message keeps its
//! printed stamp in [`Message::logged_time_ns`]: `.relations` files and
//! corrected logs key scans by it.
//!
//! A damaged stamp after a gap of more than ~90 ms can be read both ways
//! and in order; it stays as printed. The burst after intel's 3.5 s gap at
//! 538.5 s (541.975940 … 541.999750, then 541.100238, …) is read as
//! damaged (541.097594 … 541.099975): the stamps alone cannot tell that
//! from the lines after it being the ones damaged, stamped past a whole
//! second in seven digits cut to six (541.100238 for 542.00238).

use std::collections::VecDeque;

use super::Message;

/// Longest run of ambiguous stamps held back (a run of damage lasts the
/// first 100 ms of a second).
const MAX_PENDING: usize = 64;

const NS_PER_S: i64 = 1_000_000_000;

/// Readings of a printed stamp with lost leading zeros restored, latest
/// first; empty unless the stamp is whole microseconds ending in 0.
fn damaged_readings(printed_ns: i64) -> Vec<i64> {
    let (sec, frac_ns) = (
        printed_ns.div_euclid(NS_PER_S),
        printed_ns.rem_euclid(NS_PER_S),
    );
    if frac_ns % 1000 != 0 {
        return Vec::new();
    }
    let usec = frac_ns / 1000;
    // Each trailing zero may be a leading zero that was lost.
    let mut out = Vec::new();
    let mut u = usec;
    while u > 0 && u % 10 == 0 {
        u /= 10;
        out.push(sec * NS_PER_S + u * 1000);
    }
    out
}

/// Whether the damage could have produced this stamp: it is held until a
/// later stamp bounds it.
fn ambiguous(printed_ns: i64) -> bool {
    let frac_ns = printed_ns.rem_euclid(NS_PER_S);
    frac_ns != 0 && frac_ns % 10_000 == 0
}

/// What a line's time is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Stamp {
    /// Borrowed from the line before (a PARAM without an ipc_timestamp).
    Borrowed,
    /// The line's own, printed to six decimals: it may have lost zeros.
    SixDecimals,
    /// The line's own, printed to six decimals starting with a zero: the
    /// log keeps its zeros, and none of its stamps is damaged.
    LeadingZero,
    /// The line's own, printed otherwise.
    Other,
}

impl Stamp {
    /// The kind of a printed stamp.
    pub(crate) fn of(text: &str) -> Self {
        match text.split_once('.') {
            Some((_, frac)) if frac.len() == 6 && frac.starts_with('0') => Self::LeadingZero,
            Some((_, frac)) if frac.len() == 6 => Self::SixDecimals,
            _ => Self::Other,
        }
    }
}

/// The stage between the CARMEN line parser and the reader's caller.
#[derive(Debug, Default)]
pub(crate) struct StampRepair {
    /// Messages held back behind an ambiguous stamp, each with whether it
    /// carries a time of its own.
    pending: VecDeque<(Message, bool)>,
    ready: VecDeque<Message>,
    /// The last time passed on.
    last_ns: Option<i64>,
    /// Whether a stamp has shown that the log prints its leading zeros.
    keeps_zeros: bool,
}

impl StampRepair {
    /// Takes the next message in file order, with what its time is.
    pub(crate) fn push(&mut self, mut msg: Message, stamp: Stamp) {
        let timed = stamp != Stamp::Borrowed;
        self.keeps_zeros |= stamp == Stamp::LeadingZero;
        if !timed && self.pending.is_empty() {
            msg.time_ns = self.last_ns.unwrap_or(msg.time_ns);
            self.ready.push_back(msg);
            return;
        }
        let held = stamp == Stamp::SixDecimals
            && ambiguous(msg.time_ns)
            && self.pending.len() < MAX_PENDING;
        if !timed || held {
            self.pending.push_back((msg, timed));
            return;
        }
        // Read as printed (it could not be damaged, or too many are held),
        // this stamp bounds the held ones.
        let time = msg.time_ns;
        self.release(Some(time));
        self.set_time(&mut msg, time);
        self.ready.push_back(msg);
    }

    /// At the end of the log: what is held is read without an upper bound.
    pub(crate) fn finish(&mut self) {
        self.release(None);
    }

    /// The next message with its time repaired, if one is ready.
    pub(crate) fn pop(&mut self) -> Option<Message> {
        self.ready.pop_front()
    }

    /// Whether messages are held back.
    pub(crate) fn holds(&self) -> bool {
        !self.pending.is_empty()
    }

    /// The printed stamp if it is in order (not before the last time, not
    /// after `upper`) or the log keeps its zeros, else the latest damaged
    /// reading that is in order, else the printed one (a disorder the
    /// damage does not explain is left alone).
    fn choose(&self, printed: i64, upper: Option<i64>) -> i64 {
        let lo = self.last_ns.unwrap_or(i64::MIN);
        let hi = upper.unwrap_or(i64::MAX);
        let fits = |t: i64| lo <= t && t <= hi;
        if fits(printed) || self.keeps_zeros {
            return printed;
        }
        damaged_readings(printed)
            .into_iter()
            .find(|&t| fits(t))
            .unwrap_or(printed)
    }

    fn set_time(&mut self, msg: &mut Message, time: i64) {
        if time != msg.time_ns {
            msg.logged_time_ns = Some(msg.time_ns);
            msg.time_ns = time;
        }
        self.last_ns = Some(self.last_ns.map_or(time, |l| l.max(time)));
    }

    /// Passes on what is held. The stamps are read from the last back, each
    /// bounded by the one after it: a damaged stamp can push the one before
    /// it, in order as printed, out of order (intel: ODOM 922.230000, FLASER
    /// 922.647700, ODOM 922.473318 are 922.023, 922.06477, 922.473318).
    fn release(&mut self, upper: Option<i64>) {
        let mut times = vec![None; self.pending.len()];
        let mut bound = upper;
        for (time, (msg, timed)) in times.iter_mut().zip(&self.pending).rev() {
            if *timed {
                let t = self.choose(msg.time_ns, bound);
                if bound.is_none_or(|b| t <= b) {
                    bound = Some(t);
                }
                *time = Some(t);
            }
        }
        for time in times {
            let Some((mut msg, _)) = self.pending.pop_front() else {
                break;
            };
            match time {
                Some(t) => self.set_time(&mut msg, t),
                None => msg.time_ns = self.last_ns.unwrap_or(msg.time_ns),
            }
            self.ready.push_back(msg);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logs::{MessageData, parse_time_ns};

    fn at(stamp: &str) -> Message {
        Message {
            stream: 0,
            time_ns: parse_time_ns(stamp).unwrap(),
            logged_time_ns: None,
            data: MessageData::Other(0),
        }
    }

    /// Runs printed stamps through the stage: (time, logged) as printed.
    fn repair(stamps: &[&str]) -> Vec<(String, Option<String>)> {
        let show = |t: i64| {
            format!(
                "{}.{:06}",
                t.div_euclid(NS_PER_S),
                t.rem_euclid(NS_PER_S) / 1000
            )
        };
        let mut stage = StampRepair::default();
        let mut out = Vec::new();
        for s in stamps {
            stage.push(at(s), Stamp::of(s));
            out.extend(std::iter::from_fn(|| stage.pop()));
        }
        stage.finish();
        out.extend(std::iter::from_fn(|| stage.pop()));
        out.into_iter()
            .map(|m| (show(m.time_ns), m.logged_time_ns.map(show)))
            .collect()
    }

    #[test]
    fn lost_leading_zeros_are_restored_where_the_next_stamp_shows_them() {
        // intel's stamps around t = 858 s, as printed.
        let out = repair(&["857.995012", "858.404130", "858.416720", "858.101002"]);
        assert_eq!(
            out,
            [
                ("857.995012".into(), None),
                ("858.040413".into(), Some("858.404130".into())),
                ("858.041672".into(), Some("858.416720".into())),
                ("858.101002".into(), None),
            ]
        );
    }

    #[test]
    fn a_damaged_stamp_can_bound_the_one_before_it() {
        let out = repair(&["921.993132", "922.230000", "922.647700", "922.473318"]);
        assert_eq!(out[1], ("922.023000".into(), Some("922.230000".into())));
        assert_eq!(out[2], ("922.064770".into(), Some("922.647700".into())));
        assert_eq!(out[3], ("922.473318".into(), None));
    }

    #[test]
    fn a_log_in_order_passes_unchanged() {
        // Stamps ending in zeros, a gap, whole seconds: nothing is out of order.
        let stamps = [
            "10.000000",
            "10.100000",
            "10.500000",
            "12.040000",
            "12.050001",
            "13.000000",
            "13.100010",
            "13.120000",
        ];
        let out = repair(&stamps);
        let expected: Vec<(String, Option<String>)> =
            stamps.iter().map(|s| (s.to_string(), None)).collect();
        assert_eq!(out, expected);
    }

    #[test]
    fn a_log_that_keeps_its_zeros_is_not_repaired() {
        // The same stamps as above after one that shows a leading zero:
        // 858.404130 ahead of 858.101002 is then the log's own disorder.
        let out = repair(&["857.095012", "858.404130", "858.101002"]);
        assert!(out.iter().all(|(_, logged)| logged.is_none()), "{out:?}");
    }

    #[test]
    fn a_disorder_the_damage_does_not_explain_is_left_alone() {
        let out = repair(&["20.500001", "20.300001", "20.600001"]);
        assert!(out.iter().all(|(_, logged)| logged.is_none()));
        assert_eq!(out[1].0, "20.300001");
    }

    #[test]
    fn messages_without_a_time_keep_their_place_and_take_the_repaired_one() {
        let mut stage = StampRepair::default();
        stage.push(at("857.995012"), Stamp::SixDecimals);
        stage.push(at("858.404130"), Stamp::SixDecimals);
        stage.push(at("858.404130"), Stamp::Borrowed);
        assert!(stage.holds());
        stage.push(at("858.101002"), Stamp::SixDecimals);
        let times: Vec<i64> = std::iter::from_fn(|| stage.pop())
            .map(|m| m.time_ns)
            .collect();
        let t = |s| parse_time_ns(s).unwrap();
        assert_eq!(
            times,
            [
                t("857.995012"),
                t("858.040413"),
                t("858.040413"),
                t("858.101002")
            ]
        );
    }
}
