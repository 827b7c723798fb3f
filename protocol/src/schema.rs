//! The OpenAPI schemas of the types whose serde form is written by hand: the ids (checked
//! where they enter) and the quality flags (a number on the wire). Each states the rule its
//! type checks, so that a client or a fuzzer built from the document sends what is
//! accepted; the server's tests compare the two.

use crate::{MAX_RESPONDER_NAME, ResponderName, Seq, SessionId, StrideFlags};
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::{KnownFormat, ObjectBuilder, Schema, SchemaFormat, Type};
use utoipa::{PartialSchema, ToSchema};

/// The pattern of a [`ResponderName`]: 1 to [`MAX_RESPONDER_NAME`] ASCII letters, digits,
/// `-`, `_` or `.`.
pub const RESPONDER_NAME_PATTERN: &str = "^[A-Za-z0-9._-]{1,64}$";

const _: () = assert!(MAX_RESPONDER_NAME == 64, "RESPONDER_NAME_PATTERN says 64");

fn integer(description: &str, minimum: i64, maximum: i64) -> RefOr<Schema> {
    ObjectBuilder::new()
        .schema_type(Type::Integer)
        .format(Some(SchemaFormat::KnownFormat(KnownFormat::Int64)))
        .minimum(Some(minimum))
        .maximum(Some(maximum))
        .description(Some(description))
        .into()
}

/// A heading: radians in [-pi, pi] (utoipa's bounds take literals, and a literal pi is
/// clippy's `approx_constant`).
pub(crate) fn heading() -> Schema {
    ObjectBuilder::new()
        .schema_type(Type::Number)
        .format(Some(SchemaFormat::KnownFormat(KnownFormat::Double)))
        .minimum(Some(-std::f64::consts::PI))
        .maximum(Some(std::f64::consts::PI))
        .description(Some(
            "Direction of travel, clockwise from north (rad, in [-pi, pi])",
        ))
        .into()
}

/// A string that is one of `names` (a vocabulary of [`crate::kinds`]).
pub(crate) fn names(names: &[&str]) -> RefOr<Schema> {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(names.iter().copied()))
        .description(Some(format!("One of: {}", names.join(", "))))
        .into()
}

impl PartialSchema for ResponderName {
    fn schema() -> RefOr<Schema> {
        ObjectBuilder::new()
            .schema_type(Type::String)
            .pattern(Some(RESPONDER_NAME_PATTERN))
            .min_length(Some(1))
            .max_length(Some(MAX_RESPONDER_NAME))
            .description(Some(
                "A responder's name: 1 to 64 ASCII letters, digits, '-', '_' or '.'",
            ))
            .into()
    }
}

impl ToSchema for ResponderName {}

impl PartialSchema for SessionId {
    fn schema() -> RefOr<Schema> {
        integer("A session's id, from 1", 1, i64::MAX)
    }
}

impl ToSchema for SessionId {}

impl PartialSchema for Seq {
    fn schema() -> RefOr<Schema> {
        integer(
            "A stride's sequence number within its session, from 1 to 2^63-1",
            1,
            i64::MAX,
        )
    }
}

impl ToSchema for Seq {}

impl PartialSchema for StrideFlags {
    fn schema() -> RefOr<Schema> {
        ObjectBuilder::new()
            .schema_type(Type::Integer)
            .format(Some(SchemaFormat::KnownFormat(KnownFormat::Int32)))
            .minimum(Some(0))
            .maximum(Some(255))
            .description(Some(
                "Quality flags, the bits of one byte: 1 gap, 2 swing-timeout, 4 untracked, \
                 8 mag-rejected, 16 time-anomaly, 32 gyro-correction-skipped, \
                 64 moving-start, 128 long-swing",
            ))
            .into()
    }
}

impl ToSchema for StrideFlags {}
