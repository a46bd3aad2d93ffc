//! Unit and property tests of KRL value text: controller samples, tolerant forms, errors,
//! assignment and the exact round trip.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::*;
use proptest::prelude::*;
use tcpcal_geometry::KukaFrame;

#[test]
fn controller_e6pos() {
    let text = " {E6POS: X 1.0, Y 2.0, Z 3.0, A 0.0, B 90.0, C 0.0, S 2, T 10, E1 0.0, E2 0.0, E3 0.0, E4 0.0, E5 0.0, E6 0.0}\r\n";
    let v = KrlValue::parse(text).unwrap();
    let p = v.as_e6pos().unwrap();
    assert_eq!(
        (p.x, p.y, p.z, p.a, p.b, p.c),
        (1.0, 2.0, 3.0, 0.0, 90.0, 0.0)
    );
    assert_eq!((p.s, p.t), (Some(2), Some(10)));
    assert_eq!(p.e, [Some(0.0); 6]);
    assert_eq!(
        v.to_krl(),
        "{E6POS: X 1.0, Y 2.0, Z 3.0, A 0.0, B 90.0, C 0.0, S 2, T 10, E1 0.0, E2 0.0, E3 0.0, E4 0.0, E5 0.0, E6 0.0}"
    );
}

#[test]
fn tolerant_forms() {
    assert_eq!(KrlValue::parse(" TRUE ").unwrap(), KrlValue::Bool(true));
    assert_eq!(KrlValue::parse("false").unwrap(), KrlValue::Bool(false));
    assert_eq!(KrlValue::parse("-42").unwrap(), KrlValue::Int(-42));
    assert_eq!(KrlValue::parse("1.5E+02").unwrap(), KrlValue::Real(150.0));
    assert_eq!(KrlValue::parse(".5").unwrap(), KrlValue::Real(0.5));
    assert_eq!(KrlValue::parse("'B010'").unwrap(), KrlValue::Int(2));
    assert_eq!(KrlValue::parse("'H1F'").unwrap(), KrlValue::Int(31));
    assert_eq!(KrlValue::parse("#t1").unwrap(), KrlValue::Enum("T1".into()));
    assert_eq!(
        KrlValue::parse("\"KR 10 R1100 sixx\"").unwrap(),
        KrlValue::Str("KR 10 R1100 sixx".into())
    );
    // Integers in REAL fields, lower case, odd spacing, no type prefix.
    let v = KrlValue::parse("{ x 1 ,y -2.5,Z 3, a 0, b 90, c 0 , s 'B010' }").unwrap();
    let Ok(p) = v.as_e6pos() else { panic!("{v:?}") };
    assert_eq!((p.x, p.y, p.b, p.s), (1.0, -2.5, 90.0, Some(2)));
    // Partial aggregate.
    let v = KrlValue::parse("{X 1, Y 2}").unwrap();
    assert_eq!(
        v,
        KrlValue::Struct(Aggregate {
            type_name: None,
            fields: vec![
                ("X".into(), KrlValue::Int(1)),
                ("Y".into(), KrlValue::Int(2))
            ],
        })
    );
    assert!(matches!(
        v.as_e6pos(),
        Err(KrlParseError::MissingField { field: "Z", .. })
    ));
    let v = KrlValue::parse("{E6AXIS: A1 0, A2 -90, A3 90, A4 0, A5 0, A6 0}").unwrap();
    assert_eq!(v.as_e6axis().unwrap().a, [0.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
    let v = KrlValue::parse("{FRAME: X 4.11, Y -21.95, Z 187.58, A 0, B 0, C 0}").unwrap();
    assert!(matches!(v, KrlValue::Frame(_)));
}

#[test]
fn nested_structures_and_their_frames() {
    let text = "{LOAD: M 1.0, CM {FRAME: X 0, Y 0, Z 50, A 0, B 0, C 0}, J {X 0.1, Y 0.1, Z 0.1}}";
    let v = KrlValue::parse(text).unwrap();
    let KrlValue::Struct(agg) = &v else {
        panic!("{v:?}")
    };
    assert_eq!(agg.type_name.as_deref(), Some("LOAD"));
    assert_eq!(agg.fields[0], ("M".to_string(), KrlValue::Real(1.0)));
    assert!(matches!(agg.fields[1].1, KrlValue::Frame(Frame { z, .. }) if z == 50.0));
    assert_eq!(KrlValue::parse(&v.to_krl()).unwrap(), v);
    // Changing a nested field keeps the rest.
    let new = v.assign(&KrlValue::parse("{CM {Z 60}}").unwrap()).unwrap();
    let KrlValue::Struct(agg) = &new else {
        panic!("{new:?}")
    };
    assert!(matches!(agg.fields[1].1, KrlValue::Frame(Frame { z, .. }) if z == 60.0));
    assert_eq!(agg.fields[2], v.to_aggregate().unwrap().fields[2]);
}

#[test]
fn real_formatting() {
    assert_eq!(format_real(620.0), "620.0");
    assert_eq!(format_real(-0.0), "-0.0");
    assert_eq!(format_real(1e-7), "1.0E-7");
    assert_eq!(format_real(1.5e20), "1.5E20");
    assert_eq!(format_real(0.1), "0.1");
}

#[test]
fn errors_say_where_and_what() {
    let e = KrlValue::parse("{E6POS: X 1.0, Y }").unwrap_err();
    assert!(
        matches!(e, KrlParseError::Unexpected { position: 17, .. }),
        "{e}"
    );
    let e = KrlValue::parse("{X 1.0 Y 2.0}").unwrap_err();
    assert!(
        matches!(
            e,
            KrlParseError::Unexpected {
                position: 7,
                expected: "`,` or `}`",
                ..
            }
        ),
        "{e}"
    );
    assert!(matches!(
        KrlValue::parse("{E6POS: Q 1}"),
        Err(KrlParseError::UnknownField { position: 8, .. })
    ));
    assert!(matches!(
        KrlValue::parse("{E6POS: X TRUE}"),
        Err(KrlParseError::WrongFieldType { .. })
    ));
    assert!(matches!(
        KrlValue::parse("{X 1, X 2}"),
        Err(KrlParseError::DuplicateField { position: 6, .. })
    ));
    assert!(matches!(
        KrlValue::parse("99999999999"),
        Err(KrlParseError::BadNumber { .. })
    ));
    assert!(matches!(
        KrlValue::parse("1e999"),
        Err(KrlParseError::BadNumber { .. })
    ));
    assert!(matches!(
        KrlValue::parse("TRUE FALSE"),
        Err(KrlParseError::TrailingText { position: 5, .. })
    ));
    assert!(matches!(
        KrlValue::parse(""),
        Err(KrlParseError::Unexpected { position: 0, .. })
    ));
    assert!(matches!(
        KrlValue::parse("\"open"),
        Err(KrlParseError::Unexpected { position: 0, .. })
    ));
    let deep = format!("{}{}", "{A ".repeat(100), "}".repeat(100));
    assert!(matches!(
        KrlValue::parse(&deep),
        Err(KrlParseError::TooDeep { .. })
    ));
}

#[test]
fn assignment_semantics() {
    let cur = KrlValue::E6Pos(E6Pos::from_kuka(
        &KukaFrame::new(1.0, 2.0, 3.0, 0.0, 90.0, 0.0),
        Some(2),
        Some(10),
    ));
    let upd = KrlValue::parse("{X 10, C 5.5}").unwrap();
    let new = cur.assign(&upd).unwrap().as_e6pos().unwrap();
    assert_eq!((new.x, new.y, new.c, new.s), (10.0, 2.0, 5.5, Some(2)));
    assert!(cur.assign(&KrlValue::parse("{Q 1}").unwrap()).is_err());
    assert!(cur.assign(&KrlValue::Bool(true)).is_err());
    assert_eq!(
        KrlValue::Real(1.0).assign(&KrlValue::Int(3)).unwrap(),
        KrlValue::Real(3.0)
    );
    assert!(KrlValue::Int(1).assign(&KrlValue::Real(3.0)).is_err());
    assert!(KrlValue::Bool(false).assign(&KrlValue::Int(1)).is_err());
    // A full FRAME can be written into an E6POS variable (fields are a subset).
    let f = KrlValue::Frame(KukaFrame::new(7.0, 8.0, 9.0, 1.0, 2.0, 3.0));
    let new = cur.assign(&f).unwrap().as_e6pos().unwrap();
    assert_eq!((new.x, new.a, new.t), (7.0, 1.0, Some(10)));
}

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        any::<f64>().prop_filter("finite", |v| v.is_finite()),
        -2000.0f64..2000.0,
        Just(0.0),
        Just(-0.0),
    ]
}

fn opt_ext() -> impl Strategy<Value = [Option<f64>; 6]> {
    proptest::array::uniform6(proptest::option::of(finite()))
}

fn value_strategy() -> impl Strategy<Value = KrlValue> {
    let leaf =
        prop_oneof![
            any::<bool>().prop_map(KrlValue::Bool),
            any::<i32>().prop_map(KrlValue::Int),
            finite().prop_map(KrlValue::Real),
            "[ -!#-~]{0,12}".prop_map(KrlValue::Str),
            "[A-Z_][A-Z0-9_]{0,8}".prop_map(KrlValue::Enum),
            (
                proptest::array::uniform6(finite()),
                proptest::option::of(0i32..8),
                proptest::option::of(0i32..64),
                opt_ext()
            )
                .prop_map(|([x, y, z, a, b, c], s, t, e)| KrlValue::E6Pos(E6Pos {
                    x,
                    y,
                    z,
                    a,
                    b,
                    c,
                    s,
                    t,
                    e
                })),
            (proptest::array::uniform6(finite()), opt_ext())
                .prop_map(|(a, e)| KrlValue::E6Axis(E6Axis { a, e })),
            proptest::array::uniform6(finite())
                .prop_map(|[x, y, z, a, b, c]| KrlValue::Frame(Frame { x, y, z, a, b, c })),
            (
                proptest::array::uniform6(finite()),
                proptest::option::of(any::<i32>()),
                proptest::option::of(any::<i32>())
            )
                .prop_map(|([x, y, z, a, b, c], s, t)| KrlValue::Pos(Pos {
                    x,
                    y,
                    z,
                    a,
                    b,
                    c,
                    s,
                    t
                })),
        ];
    leaf.prop_recursive(3, 24, 5, |inner| {
        (
            proptest::option::of("(LOAD|INERTIA|MY_T)"),
            proptest::collection::btree_map("[A-Z][A-Z0-9_]{0,5}", inner, 0..5),
        )
            .prop_map(|(type_name, fields)| {
                KrlValue::Struct(Aggregate {
                    type_name,
                    fields: fields.into_iter().collect(),
                })
            })
    })
}

/// Bit-exact equality (PartialEq treats 0.0 == -0.0).
fn same_bits(a: &KrlValue, b: &KrlValue) -> bool {
    match (a, b) {
        (KrlValue::Real(x), KrlValue::Real(y)) => x.to_bits() == y.to_bits(),
        _ => match (a.to_aggregate(), b.to_aggregate()) {
            (Some(x), Some(y)) => {
                x.type_name == y.type_name
                    && x.fields.len() == y.fields.len()
                    && x.fields
                        .iter()
                        .zip(&y.fields)
                        .all(|((n1, v1), (n2, v2))| n1 == n2 && same_bits(v1, v2))
            }
            (None, None) => a == b,
            _ => false,
        },
    }
}

fn contains_str(v: &KrlValue) -> bool {
    match v {
        KrlValue::Str(_) => true,
        KrlValue::Struct(a) => a.fields.iter().any(|(_, v)| contains_str(v)),
        _ => false,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn round_trip_is_exact(v in value_strategy()) {
        let text = v.to_krl();
        let back = KrlValue::parse(&text);
        prop_assert_eq!(back.as_ref(), Ok(&v), "{}", text);
        if let Ok(back) = back {
            prop_assert!(same_bits(&back, &v), "{}", text);
        }
    }

    #[test]
    fn round_trip_survives_whitespace_and_case(v in value_strategy()) {
        // Text inside strings is kept verbatim, so only reshape values without any.
        prop_assume!(!contains_str(&v));
        let text = format!("  \t{}\r\n", v.to_krl().replace(", ", " ,\n "));
        prop_assert_eq!(KrlValue::parse(&text.to_lowercase()), Ok(v));
    }

    #[test]
    fn arbitrary_text_never_panics(s in "\\PC{0,64}") {
        let _ = KrlValue::parse(&s);
    }

    #[test]
    fn krl_like_text_never_panics(s in "[{}:, #'\"A-Z0-9a-z.+\\-E]{0,80}") {
        if let Ok(v) = KrlValue::parse(&s) {
            // Whatever parses re-formats to text that parses to the same value.
            prop_assert_eq!(KrlValue::parse(&v.to_krl()), Ok(v));
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
        let s = String::from_utf8_lossy(&bytes);
        let _ = KrlValue::parse(&s);
    }
}
