//! The rules the server enforces on identifiers, stated in the document so that a client generated
//! from it sends only what the server takes: every id (a path or query parameter, or a body or
//! answer property named `id` or `…_id`) is 1–64 characters of letters, digits, `.`, `_` or `-`,
//! starting with a letter or digit (`asterism_model::map::check_id`), and so is each colour of a
//! map's palette and of an LED; a `name` is 1–200
//! characters without control characters and not only white space (`check_name`); a map version is
//! an integer ≥ 1.

use asterism_model::map::{MAX_ID_LEN, MAX_NAME_LEN};
use utoipa::openapi::path::{Operation, Parameter, ParameterIn};
use utoipa::openapi::schema::{ArrayItems, Object, Schema, SchemaType, Type};
use utoipa::openapi::{OpenApi, RefOr};

/// [`asterism_model::map::check_id`]'s rule as an ECMA-262 pattern (the length is stated apart).
pub const ID_PATTERN: &str = "^[A-Za-z0-9][A-Za-z0-9._-]*$";

/// [`asterism_model::map::check_name`]'s rule: no control character, not only white space (the
/// length is stated apart).
pub const NAME_PATTERN: &str = "^[^\\u0000-\\u001f\\u007f-\\u009f]*[^\\s\\u0000-\\u001f\\u007f-\\u009f][^\\u0000-\\u001f\\u007f-\\u009f]*$";

/// Path and query parameters that are ids.
const ID_PARAMETERS: [(&str, &str); 6] = [
    ("path", "id"),
    ("path", "map"),
    ("path", "landmark_id"),
    ("query", "robot"),
    ("query", "map"),
    ("query", "vocabulary"),
];

/// Body and answer properties that are ids (an LED's `colour` names one of its map's palette).
const ID_PROPERTIES: [&str; 7] = [
    "id",
    "colour",
    "map_id",
    "landmark_id",
    "place_id",
    "vocabulary_id",
    "robot_id",
];

/// States the id and version rules on every parameter and schema of `doc`.
pub fn state(doc: &mut OpenApi) {
    for item in doc.paths.paths.values_mut() {
        let ops = [
            item.get.as_mut(),
            item.post.as_mut(),
            item.put.as_mut(),
            item.delete.as_mut(),
        ];
        for op in ops.into_iter().flatten() {
            parameters(op);
            if let Some(RefOr::T(body)) = op.request_body.as_mut() {
                for content in body.content.values_mut() {
                    if let RefOr::T(content) = content
                        && let Some(schema) = content.schema.as_mut()
                    {
                        walk(schema);
                    }
                }
            }
        }
    }
    if let Some(components) = doc.components.as_mut() {
        components.schemas.values_mut().for_each(walk);
    }
}

/// The id rule on id parameters, the version rule on `version`.
fn parameters(op: &mut Operation) {
    for p in op.parameters.iter_mut().flatten() {
        let RefOr::T(p) = p else { continue };
        let place = match p.parameter_in {
            ParameterIn::Path => "path",
            ParameterIn::Query => "query",
            _ => continue,
        };
        let id = ID_PARAMETERS.contains(&(place, p.name.as_str()));
        let version = is_version(p);
        let Some(RefOr::T(Schema::Object(o))) = p.schema.as_mut() else {
            continue;
        };
        if id {
            id_rule(o);
        } else if version {
            o.minimum = Some(1.into());
        }
    }
}

fn is_version(p: &Parameter) -> bool {
    p.parameter_in == ParameterIn::Path && p.name == "version"
}

/// The id rule on every string property named like an id, in `schema` and the schemas inside it.
fn walk(schema: &mut RefOr<Schema>) {
    let RefOr::T(schema) = schema else { return };
    match schema {
        Schema::Object(o) => {
            for (name, property) in o.properties.iter_mut() {
                if ID_PROPERTIES.contains(&name.as_str())
                    && let RefOr::T(Schema::Object(p)) = property
                {
                    id_rule(p);
                } else if name == "name"
                    && let RefOr::T(Schema::Object(p)) = property
                {
                    name_rule(p);
                } else if name == "palette"
                    && let RefOr::T(Schema::Array(a)) = property
                    && let ArrayItems::RefOrSchema(items) = &mut a.items
                    && let RefOr::T(Schema::Object(colour)) = items.as_mut()
                {
                    id_rule(colour);
                    a.unique_items = true;
                }
                walk(property);
            }
            if let Some(extra) = o.additional_properties.as_deref_mut()
                && let utoipa::openapi::schema::AdditionalProperties::RefOr(s) = extra
            {
                walk(s);
            }
        }
        Schema::Array(a) => {
            if let ArrayItems::RefOrSchema(items) = &mut a.items {
                walk(items);
            }
        }
        Schema::OneOf(one) => one.items.iter_mut().for_each(walk),
        Schema::AllOf(all) => all.items.iter_mut().for_each(walk),
        Schema::AnyOf(any) => any.items.iter_mut().for_each(walk),
        _ => {}
    }
}

/// Makes a string schema an id's: the pattern and 1–64 characters. Other types are left alone.
fn id_rule(o: &mut Object) {
    if is_string(o) {
        o.pattern = Some(ID_PATTERN.into());
        o.min_length = Some(1);
        o.max_length = Some(MAX_ID_LEN);
    }
}

/// Makes a string schema a name's: the pattern and 1–200 characters.
fn name_rule(o: &mut Object) {
    if is_string(o) {
        o.pattern = Some(NAME_PATTERN.into());
        o.min_length = Some(1);
        o.max_length = Some(MAX_NAME_LEN);
    }
}

fn is_string(o: &Object) -> bool {
    match &o.schema_type {
        SchemaType::Type(t) => *t == Type::String,
        SchemaType::Array(ts) => ts.contains(&Type::String),
        SchemaType::AnyValue => false,
    }
}
