//! The one error type of KRL value text: where the text is wrong and what was expected.

/// Why KRL text could not be read, or a value is not of the type asked for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KrlParseError {
    /// The text does not follow KRL value syntax at `position`.
    #[error(
        "malformed KRL value at byte {position}: expected {expected}, found {found}; check the variable text"
    )]
    Unexpected {
        /// Byte offset into the text.
        position: usize,
        /// What the parser expected at that point.
        expected: &'static str,
        /// The text found there (a short excerpt, or "end of text").
        found: String,
    },
    /// A numeric literal that is not a valid 32-bit INT or finite REAL.
    #[error("KRL number `{text}` at byte {position} is not a valid INT (32 bit) or finite REAL")]
    BadNumber {
        /// Byte offset of the literal.
        position: usize,
        /// The literal.
        text: String,
    },
    /// The same field twice in one aggregate.
    #[error("KRL aggregate field {field} appears twice (at byte {position}); give each field once")]
    DuplicateField {
        /// Byte offset of the second occurrence.
        position: usize,
        /// The field name.
        field: String,
    },
    /// A field that the named structure type does not have.
    #[error("KRL type {type_name} has no field {field} (at byte {position})")]
    UnknownField {
        /// Byte offset of the field name (0 when not from text).
        position: usize,
        /// The structure type.
        type_name: &'static str,
        /// The field name.
        field: String,
    },
    /// A field of a known structure type holding a value of the wrong kind.
    #[error("field {field} of KRL type {type_name} must be {expected} (at byte {position})")]
    WrongFieldType {
        /// Byte offset of the field name (0 when not from text).
        position: usize,
        /// The structure type.
        type_name: &'static str,
        /// The field name.
        field: String,
        /// The kind of value required.
        expected: &'static str,
    },
    /// Aggregates nested deeper than [`MAX_NESTING_DEPTH`](super::MAX_NESTING_DEPTH).
    #[error("KRL aggregates nested deeper than {max} levels at byte {position}")]
    TooDeep {
        /// Byte offset of the opening brace that went too deep.
        position: usize,
        /// The limit.
        max: usize,
    },
    /// Text left over after a complete value.
    #[error("unexpected text after the KRL value at byte {position}: {found}")]
    TrailingText {
        /// Byte offset of the leftover text.
        position: usize,
        /// A short excerpt of it.
        found: String,
    },
    /// The value is valid KRL but not of the type the caller needs.
    #[error("expected a KRL {expected} value, got {found}")]
    WrongType {
        /// The type needed.
        expected: &'static str,
        /// The type received.
        found: String,
    },
    /// An aggregate lacks a field the typed value needs.
    #[error("KRL {type_name} value lacks field {field}; send all of its components")]
    MissingField {
        /// The structure type.
        type_name: &'static str,
        /// The missing field.
        field: &'static str,
    },
}
