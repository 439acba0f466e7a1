use std::collections::HashSet;

use utoipa::openapi::RefOr;
use utoipa::openapi::path::{Operation, ParameterIn};

use crate::http::openapi;

/// Every operation of the document, with its path and method.
fn operations(doc: &utoipa::openapi::OpenApi) -> Vec<(String, &'static str, &Operation)> {
    let mut out = Vec::new();
    for (path, item) in &doc.paths.paths {
        for (method, op) in [
            ("get", &item.get),
            ("post", &item.post),
            ("put", &item.put),
            ("delete", &item.delete),
        ] {
            if let Some(op) = op {
                out.push((path.clone(), method, op));
            }
        }
    }
    out
}

#[test]
fn the_document_is_openapi_3_1_with_one_id_per_operation() {
    let doc = openapi();
    let json = serde_json::to_value(&doc).unwrap();
    assert_eq!(json["openapi"], "3.1.0");
    let ops = operations(&doc);
    // 55 operations on 36 paths: every route of the router (the router is built from the same
    // annotated handlers, so a route cannot be missing here), the documentation's two included.
    assert_eq!(
        ops.len(),
        55,
        "{:?}",
        ops.iter().map(|o| (&o.0, o.1)).collect::<Vec<_>>()
    );
    let ids: HashSet<&str> = ops
        .iter()
        .map(|(_, _, op)| op.operation_id.as_deref().expect("operation id"))
        .collect();
    assert_eq!(ids.len(), ops.len(), "operation ids are unique");
}

#[test]
fn every_path_parameter_is_declared_and_every_error_is_the_error_schema() {
    let doc = openapi();
    for (path, method, op) in operations(&doc) {
        let declared: HashSet<String> = op
            .parameters
            .iter()
            .flatten()
            .filter_map(|p| match p {
                RefOr::T(p) if p.parameter_in == ParameterIn::Path => Some(p.name.clone()),
                _ => None,
            })
            .collect();
        let in_template: HashSet<String> = path
            .split('/')
            .filter_map(|s| s.strip_prefix('{')?.strip_suffix('}'))
            .map(str::to_owned)
            .collect();
        assert_eq!(declared, in_template, "{method} {path}");
        assert!(
            op.responses
                .responses
                .keys()
                .any(|s| s.starts_with('2') || s == "101"),
            "{method} {path} documents a success"
        );
        for status in ["414", "500"] {
            assert!(
                op.responses.responses.contains_key(status),
                "{method} {path} {status}"
            );
        }
        for (status, r) in &op.responses.responses {
            let RefOr::T(r) = r else { panic!("{status}") };
            let Some(json) = r.content.get("application/json") else {
                continue; // the health probes answer plain text
            };
            if status.starts_with('4') || status.starts_with('5') {
                let content = serde_json::to_value(json).unwrap();
                assert_eq!(
                    content["schema"]["$ref"], "#/components/schemas/ErrorBody",
                    "{method} {path} {status}"
                );
            }
        }
    }
}

#[test]
fn standard_errors_follow_the_operation_shape() {
    let doc = openapi();
    let op = |path: &str, method: &str| {
        operations(&doc)
            .into_iter()
            .find(|(p, m, _)| p == path && *m == method)
            .map(|(_, _, op)| op.responses.responses.keys().cloned().collect::<Vec<_>>())
            .unwrap_or_else(|| panic!("{method} {path}"))
    };
    // A read with a path parameter: no 403, no body errors.
    assert_eq!(
        op("/v1/maps/{id}", "get"),
        ["200", "401", "404", "414", "422", "500"]
    );
    // A change with a body.
    assert_eq!(
        op("/v1/maps", "post"),
        [
            "201", "400", "401", "403", "409", "413", "414", "415", "422", "500", "503"
        ]
    );
    // Even reading the keys needs an admin key.
    assert!(op("/v1/keys", "get").contains(&"403".to_owned()));
    // The health probes take no key.
    assert_eq!(op("/healthz", "get"), ["200", "414", "500"]);
}

#[test]
fn the_id_name_and_version_rules_are_stated_where_the_server_enforces_them() {
    let json = serde_json::to_value(openapi()).unwrap();
    let param = |path: &str, method: &str, name: &str| {
        json["paths"][path][method]["parameters"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .unwrap_or_else(|| panic!("{method} {path} has no {name}"))["schema"]
            .clone()
    };
    let id = param("/v1/robots/{id}", "get", "id");
    assert_eq!(id["pattern"], openapi::ID_PATTERN);
    assert_eq!(
        (id["minLength"].as_u64(), id["maxLength"].as_u64()),
        (Some(1), Some(64))
    );
    assert_eq!(
        param("/v1/maps/{map}/places", "get", "map")["pattern"],
        openapi::ID_PATTERN
    );
    assert_eq!(
        param("/v1/maps/{id}/versions/{version}", "get", "version")["minimum"],
        1
    );
    assert_eq!(
        param("/v1/robots/{id}/trajectory", "get", "limit")["minimum"],
        1
    );
    // Body properties: a robot's id, its map's id and its name.
    let robot = &json["components"]["schemas"]["NewRobot"]["properties"];
    assert_eq!(robot["id"]["pattern"], openapi::ID_PATTERN);
    assert_eq!(robot["map_id"]["pattern"], openapi::ID_PATTERN);
    assert_eq!(robot["name"]["maxLength"], 200);
    let palette = &json["components"]["schemas"]["MapDocument"]["properties"]["palette"];
    assert_eq!(
        (palette["minItems"].as_u64(), palette["maxItems"].as_u64()),
        (Some(1), Some(32))
    );
    assert_eq!(
        (&palette["uniqueItems"], &palette["items"]["pattern"]),
        (
            &serde_json::json!(true),
            &serde_json::json!(openapi::ID_PATTERN)
        )
    );
    // The patterns say what the server's checks say.
    let id_cases = [
        ("robot-1", true),
        ("a.b_c", true),
        ("-x", false),
        ("ü", false),
        ("", false),
    ];
    agree(
        openapi::ID_PATTERN,
        asterism_model::map::check_id,
        &id_cases,
    );
    let name_cases = [
        ("Hall 1", true),
        ("Zoë", true),
        ("  ", false),
        ("a\u{7}b", false),
        ("x\u{85}", false),
    ];
    agree(
        openapi::NAME_PATTERN,
        asterism_model::map::check_name,
        &name_cases,
    );
}

/// Asserts that `pattern` and the server's `check` both take exactly the cases marked true.
fn agree<E>(pattern: &str, check: fn(&str, &str) -> Result<(), E>, cases: &[(&str, bool)]) {
    let re = regex::Regex::new(pattern).unwrap();
    for &(s, ok) in cases {
        assert_eq!(
            (re.is_match(s), check("field", s).is_ok()),
            (ok, ok),
            "{s:?}"
        );
    }
}

#[test]
fn the_map_documents_bounds_are_the_validators() {
    use asterism_model::map;
    let json = serde_json::to_value(openapi()).unwrap();
    let schemas = &json["components"]["schemas"];
    let bound = |schema: &str, field: &str, key: &str| {
        let p = &schemas[schema]["properties"][field];
        // An optional field is `oneOf [null, number]` or a type list: its bound is on the number.
        p[key]
            .as_f64()
            .or_else(|| p["oneOf"].as_array()?.iter().find_map(|s| s[key].as_f64()))
    };
    let doc = "MapDocument";
    assert_eq!(
        bound(doc, "max_led_spread_m", "exclusiveMinimum"),
        Some(0.0)
    );
    assert_eq!(
        bound(doc, "max_led_spread_m", "maximum"),
        Some(map::MAX_SPREAD_M)
    );
    assert_eq!(bound(doc, "survey_sigma_m", "exclusiveMinimum"), Some(0.0));
    assert_eq!(
        bound(doc, "survey_sigma_m", "maximum"),
        Some(map::MAX_SURVEY_SIGMA_M)
    );
    assert_eq!(
        bound(doc, "landmarks", "maxItems"),
        Some(map::MAX_LANDMARKS as f64)
    );
    assert_eq!(
        bound("Landmark", "leds", "minItems"),
        Some(map::MIN_LEDS as f64)
    );
    assert_eq!(
        bound("Landmark", "leds", "maxItems"),
        Some(map::MAX_LEDS as f64)
    );
    for axis in ["x", "y"] {
        assert_eq!(bound("Led", axis, "minimum"), Some(-map::MAX_COORD_M));
        assert_eq!(bound("Led", axis, "maximum"), Some(map::MAX_COORD_M));
    }
    assert_eq!(
        schemas["Led"]["properties"]["colour"]["pattern"],
        openapi::ID_PATTERN
    );
    assert_eq!(bound("Led", "z", "exclusiveMinimum"), Some(0.0));
    assert_eq!(bound("Led", "z", "maximum"), Some(map::MAX_HEIGHT_M));
}
