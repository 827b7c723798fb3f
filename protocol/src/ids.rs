//! The names and numbers that identify things: a responder's name, a session's id, a
//! stride's seq. Each is checked once, where it enters (deserialised from JSON, parsed from
//! a path or a command line), so that code holding one never checks it again.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Longest responder name accepted (bytes).
pub const MAX_RESPONDER_NAME: usize = 64;

/// Why a name or a number was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IdError {
    /// Not a responder name.
    #[error(
        "responder names are 1 to {MAX_RESPONDER_NAME} ASCII letters, digits, '-', '_' or '.', got {0:?}"
    )]
    ResponderName(String),
    /// Not a session id.
    #[error("a session id is a whole number from 1, got {0:?}")]
    SessionId(String),
    /// Not a seq.
    #[error("seq must be between 1 and 2^63-1, got {0}")]
    Seq(String),
}

/// A responder's name: 1 to [`MAX_RESPONDER_NAME`] ASCII letters, digits, `-`, `_` or `.`
/// (safe in a path, a file name and a log line).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct ResponderName(String);

impl ResponderName {
    /// The name as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The name as an owned string.
    pub fn into_string(self) -> String {
        self.0
    }
}

impl TryFrom<String> for ResponderName {
    type Error = IdError;

    fn try_from(name: String) -> Result<Self, IdError> {
        let valid = !name.is_empty()
            && name.len() <= MAX_RESPONDER_NAME
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'));
        if valid {
            Ok(Self(name))
        } else {
            Err(IdError::ResponderName(name))
        }
    }
}

impl FromStr for ResponderName {
    type Err = IdError;

    fn from_str(s: &str) -> Result<Self, IdError> {
        Self::try_from(s.to_owned())
    }
}

impl From<ResponderName> for String {
    fn from(name: ResponderName) -> Self {
        name.0
    }
}

impl AsRef<str> for ResponderName {
    fn as_ref(&self) -> &str {
        &self.0
    }
}

impl std::borrow::Borrow<str> for ResponderName {
    fn borrow(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for ResponderName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl PartialEq<str> for ResponderName {
    fn eq(&self, other: &str) -> bool {
        self.0 == other
    }
}

impl PartialEq<&str> for ResponderName {
    fn eq(&self, other: &&str) -> bool {
        self.0 == *other
    }
}

/// The server's id of a session: a whole number from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "i64", into = "i64")]
pub struct SessionId(i64);

impl SessionId {
    /// The id as the database holds it.
    pub fn get(self) -> i64 {
        self.0
    }
}

impl TryFrom<i64> for SessionId {
    type Error = IdError;

    fn try_from(id: i64) -> Result<Self, IdError> {
        if id >= 1 {
            Ok(Self(id))
        } else {
            Err(IdError::SessionId(id.to_string()))
        }
    }
}

impl FromStr for SessionId {
    type Err = IdError;

    fn from_str(s: &str) -> Result<Self, IdError> {
        s.parse::<i64>()
            .map_err(|_| IdError::SessionId(s.to_owned()))
            .and_then(Self::try_from)
    }
}

impl From<SessionId> for i64 {
    fn from(id: SessionId) -> Self {
        id.0
    }
}

impl fmt::Display for SessionId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

/// A stride's sequence number within its session: from 1, and small enough for a signed
/// 64-bit integer (the database's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(try_from = "u64", into = "u64")]
pub struct Seq(u64);

impl Seq {
    /// The first seq of a session.
    pub const FIRST: Self = Self(1);

    /// The seq `n`, if it is one.
    pub fn new(n: u64) -> Result<Self, IdError> {
        if (1..=i64::MAX as u64).contains(&n) {
            Ok(Self(n))
        } else {
            Err(IdError::Seq(n.to_string()))
        }
    }

    /// The number.
    pub fn get(self) -> u64 {
        self.0
    }

    /// The number as the database holds it (always fits).
    pub fn as_i64(self) -> i64 {
        self.0 as i64
    }
}

impl TryFrom<u64> for Seq {
    type Error = IdError;

    fn try_from(n: u64) -> Result<Self, IdError> {
        Self::new(n)
    }
}

impl TryFrom<i64> for Seq {
    type Error = IdError;

    /// A seq as the database holds it.
    fn try_from(n: i64) -> Result<Self, IdError> {
        u64::try_from(n)
            .map_err(|_| IdError::Seq(n.to_string()))
            .and_then(Self::new)
    }
}

impl From<Seq> for u64 {
    fn from(seq: Seq) -> Self {
        seq.0
    }
}

impl fmt::Display for Seq {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn responder_names_are_checked_where_they_are_parsed() {
        for good in ["ana", "B-2_x.y", &"a".repeat(MAX_RESPONDER_NAME)] {
            assert_eq!(good.parse::<ResponderName>().unwrap().as_str(), good);
        }
        for bad in ["", "a b", "ä", "a/b", &"a".repeat(MAX_RESPONDER_NAME + 1)] {
            assert!(bad.parse::<ResponderName>().is_err(), "{bad:?}");
            assert!(serde_json::from_value::<ResponderName>(bad.into()).is_err());
        }
        let name: ResponderName = serde_json::from_str("\"ana\"").unwrap();
        assert_eq!(serde_json::to_string(&name).unwrap(), "\"ana\"");
    }

    #[test]
    fn session_ids_and_seqs_start_at_one_and_fit_the_database() {
        assert!("0".parse::<SessionId>().is_err());
        assert!("-3".parse::<SessionId>().is_err());
        assert!("x".parse::<SessionId>().is_err());
        assert_eq!("7".parse::<SessionId>().unwrap().get(), 7);
        assert!(serde_json::from_str::<SessionId>("0").is_err());
        assert!(Seq::new(0).is_err());
        assert!(Seq::new(i64::MAX as u64 + 1).is_err());
        assert_eq!(Seq::new(i64::MAX as u64).unwrap().as_i64(), i64::MAX);
        assert!(serde_json::from_str::<Seq>("0").is_err());
        assert_eq!(serde_json::from_str::<Seq>("12").unwrap().get(), 12);
    }
}
