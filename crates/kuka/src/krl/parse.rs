//! The tolerant KRL value parser: what controllers and people write (any case, whitespace,
//! partial aggregates, `1.5E+02`, bit and hex literals), with the byte position of an error.

use super::structs::{Built, StructKind, build_typed};
use super::types::{Aggregate, KrlValue};
use super::{ERROR_SNIPPET_CHARS, KrlParseError, MAX_NESTING_DEPTH};

impl KrlValue {
    /// Parses one KRL value; whitespace around it is ignored, anything else after it is an error.
    pub fn parse(text: &str) -> Result<Self, KrlParseError> {
        let mut p = Parser {
            text,
            bytes: text.as_bytes(),
            pos: 0,
        };
        let v = p.value(0)?;
        p.skip_ws();
        if p.pos < p.bytes.len() {
            return Err(KrlParseError::TrailingText {
                position: p.pos,
                found: p.snippet(),
            });
        }
        Ok(v)
    }
}

/// Recursive-descent parser over the bytes of the text (KRL value text is ASCII; any other
/// byte is simply unexpected, except inside strings).
struct Parser<'a> {
    text: &'a str,
    bytes: &'a [u8],
    pos: usize,
}

impl Parser<'_> {
    fn peek(&self) -> Option<u8> {
        self.bytes.get(self.pos).copied()
    }

    fn skip_ws(&mut self) {
        while self.peek().is_some_and(|b| b.is_ascii_whitespace()) {
            self.pos += 1;
        }
    }

    fn snippet(&self) -> String {
        if self.pos >= self.bytes.len() {
            return "end of text".into();
        }
        let rest = self.text.get(self.pos..).unwrap_or("");
        let excerpt: String = rest.chars().take(ERROR_SNIPPET_CHARS).collect();
        if excerpt.is_empty() {
            // Position inside a multi-byte character: quote the byte instead.
            format!("byte 0x{:02x}", self.bytes[self.pos])
        } else {
            format!("`{excerpt}`")
        }
    }

    fn unexpected(&self, expected: &'static str) -> KrlParseError {
        KrlParseError::Unexpected {
            position: self.pos,
            expected,
            found: self.snippet(),
        }
    }

    fn expect(&mut self, byte: u8, expected: &'static str) -> Result<(), KrlParseError> {
        self.skip_ws();
        if self.peek() == Some(byte) {
            self.pos += 1;
            Ok(())
        } else {
            Err(self.unexpected(expected))
        }
    }

    fn value(&mut self, depth: usize) -> Result<KrlValue, KrlParseError> {
        self.skip_ws();
        match self.peek() {
            Some(b'{') => self.aggregate(depth),
            Some(b'"') => self.string(),
            Some(b'#') => {
                self.pos += 1;
                let name = self
                    .ident()
                    .ok_or_else(|| self.unexpected("an ENUM name after #"))?;
                Ok(KrlValue::Enum(name))
            }
            Some(b'\'') => self.based_literal(),
            Some(b) if b.is_ascii_digit() || b == b'+' || b == b'-' || b == b'.' => self.number(),
            Some(b) if is_ident_start(b) => {
                let start = self.pos;
                let name = self.ident().unwrap_or_default();
                match name.as_str() {
                    "TRUE" => Ok(KrlValue::Bool(true)),
                    "FALSE" => Ok(KrlValue::Bool(false)),
                    _ => {
                        self.pos = start;
                        Err(self.unexpected(
                            "a value (number, TRUE/FALSE, \"text\", #ENUM or {aggregate})",
                        ))
                    }
                }
            }
            _ => {
                Err(self.unexpected("a value (number, TRUE/FALSE, \"text\", #ENUM or {aggregate})"))
            }
        }
    }

    /// An identifier, upper-cased, or `None` if there is none at the cursor.
    fn ident(&mut self) -> Option<String> {
        let start = self.pos;
        if !self.peek().is_some_and(is_ident_start) {
            return None;
        }
        while self
            .peek()
            .is_some_and(|b| is_ident_start(b) || b.is_ascii_digit())
        {
            self.pos += 1;
        }
        self.text.get(start..self.pos).map(str::to_ascii_uppercase)
    }

    fn string(&mut self) -> Result<KrlValue, KrlParseError> {
        let open = self.pos;
        self.pos += 1;
        let rest = self.text.get(self.pos..).unwrap_or("");
        match rest.find('"') {
            Some(len) => {
                let s = rest[..len].to_string();
                self.pos += len + 1;
                Ok(KrlValue::Str(s))
            }
            None => {
                self.pos = open;
                Err(self.unexpected("a closing \" for the text"))
            }
        }
    }

    /// `'B0101'` (binary) or `'H1F'` (hexadecimal) INT literal.
    fn based_literal(&mut self) -> Result<KrlValue, KrlParseError> {
        let start = self.pos;
        self.pos += 1;
        let radix = match self.peek() {
            Some(b'B' | b'b') => 2,
            Some(b'H' | b'h') => 16,
            _ => return Err(self.unexpected("B (binary) or H (hex) after '")),
        };
        self.pos += 1;
        let digits_start = self.pos;
        while self.peek().is_some_and(|b| b.is_ascii_alphanumeric()) {
            self.pos += 1;
        }
        let digits = self.text.get(digits_start..self.pos).unwrap_or("");
        if self.peek() != Some(b'\'') {
            return Err(self.unexpected("a closing ' for the literal"));
        }
        self.pos += 1;
        let text = self.text.get(start..self.pos).unwrap_or("").to_string();
        u32::from_str_radix(digits, radix)
            .ok()
            .and_then(|v| i32::try_from(v).ok())
            .map(KrlValue::Int)
            .ok_or(KrlParseError::BadNumber {
                position: start,
                text,
            })
    }

    fn number(&mut self) -> Result<KrlValue, KrlParseError> {
        let start = self.pos;
        if matches!(self.peek(), Some(b'+' | b'-')) {
            self.pos += 1;
        }
        let mut digits = 0usize;
        let mut real = false;
        while self.peek().is_some_and(|b| b.is_ascii_digit()) {
            self.pos += 1;
            digits += 1;
        }
        if self.peek() == Some(b'.') {
            real = true;
            self.pos += 1;
            while self.peek().is_some_and(|b| b.is_ascii_digit()) {
                self.pos += 1;
                digits += 1;
            }
        }
        if digits == 0 {
            self.pos = start;
            return Err(self.unexpected("a number"));
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            real = true;
            self.pos += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.pos += 1;
            }
            let exp_start = self.pos;
            while self.peek().is_some_and(|b| b.is_ascii_digit()) {
                self.pos += 1;
            }
            if self.pos == exp_start {
                return Err(self.unexpected("exponent digits"));
            }
        }
        let text = self.text.get(start..self.pos).unwrap_or("");
        let bad = || KrlParseError::BadNumber {
            position: start,
            text: text.to_string(),
        };
        if real {
            match text.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(KrlValue::Real(v)),
                _ => Err(bad()),
            }
        } else {
            text.parse::<i32>().map(KrlValue::Int).map_err(|_| bad())
        }
    }

    fn aggregate(&mut self, depth: usize) -> Result<KrlValue, KrlParseError> {
        if depth >= MAX_NESTING_DEPTH {
            return Err(KrlParseError::TooDeep {
                position: self.pos,
                max: MAX_NESTING_DEPTH,
            });
        }
        let open = self.pos;
        self.pos += 1; // '{'
        self.skip_ws();
        let mut type_name = None;
        let mut fields: Vec<(String, KrlValue)> = Vec::new();
        // Optional `TYPE:` prefix: an identifier followed by ':'.
        let save = self.pos;
        if let Some(name) = self.ident() {
            self.skip_ws();
            if self.peek() == Some(b':') {
                self.pos += 1;
                type_name = Some(name);
            } else {
                self.pos = save;
            }
        }
        let mut field_positions = Vec::new();
        loop {
            self.skip_ws();
            if self.peek() == Some(b'}') {
                self.pos += 1;
                break;
            }
            if !fields.is_empty() {
                self.expect(b',', "`,` or `}`")?;
                self.skip_ws();
                if self.peek() == Some(b'}') {
                    // Tolerate a trailing comma.
                    self.pos += 1;
                    break;
                }
            }
            let name_pos = self.pos;
            let name = self
                .ident()
                .ok_or_else(|| self.unexpected("a field name"))?;
            if fields.iter().any(|(n, _)| *n == name) {
                return Err(KrlParseError::DuplicateField {
                    position: name_pos,
                    field: name,
                });
            }
            let value = self.value(depth + 1)?;
            fields.push((name, value));
            field_positions.push(name_pos);
        }
        if let Some(kind) = type_name.as_deref().and_then(StructKind::from_name) {
            // Report a bad field at its own position.
            for (i, pos) in field_positions.iter().enumerate() {
                build_typed(kind, &fields[i..=i], *pos)?;
            }
            if let Built::Complete(v) = build_typed(kind, &fields, open)? {
                return Ok(v);
            }
        }
        Ok(KrlValue::Struct(Aggregate { type_name, fields }))
    }
}

fn is_ident_start(b: u8) -> bool {
    b.is_ascii_alphabetic() || b == b'_' || b == b'$'
}
