//! Checks a JSON message against the view channels' schemas: the part of JSON Schema they use
//! (`type`, `properties`, `required`, `items`, `minimum`, `maximum`, `maxItems`, `const`,
//! `oneOf`). Stricter than JSON Schema in one way: a field the schema does not name is an
//! error, because Foxglove finds fields by name and a misspelt one would silently not draw.

use serde_json::Value;

/// Ok, or where (a JSON path) and why `value` does not satisfy `schema`.
pub fn check(schema: &Value, value: &Value) -> Result<(), String> {
    at(schema, value, "$")
}

fn at(schema: &Value, value: &Value, path: &str) -> Result<(), String> {
    if let Some(c) = schema.get("const")
        && value != c
    {
        return Err(format!("{path}: expected {c}, found {value}"));
    }
    if let Some(options) = schema.get("oneOf").and_then(Value::as_array) {
        let matching = options
            .iter()
            .filter(|o| at(o, value, path).is_ok())
            .count();
        if matching != 1 {
            return Err(format!(
                "{path}: {value} matches {matching} of the {} alternatives, not one",
                options.len()
            ));
        }
    }
    if let Some(t) = schema.get("type").and_then(Value::as_str) {
        let ok = match t {
            "object" => value.is_object(),
            "array" => value.is_array(),
            "string" => value.is_string(),
            "boolean" => value.is_boolean(),
            "number" => value.is_number(),
            "integer" => value.is_i64() || value.is_u64(),
            other => return Err(format!("{path}: schema type {other} is not supported")),
        };
        if !ok {
            return Err(format!("{path}: expected {t}, found {value}"));
        }
    }
    if let Some(x) = value.as_f64() {
        if let Some(min) = schema.get("minimum").and_then(Value::as_f64)
            && x < min
        {
            return Err(format!("{path}: {x} is below the minimum {min}"));
        }
        if let Some(max) = schema.get("maximum").and_then(Value::as_f64)
            && x > max
        {
            return Err(format!("{path}: {x} is above the maximum {max}"));
        }
    }
    if let Some(items) = value.as_array() {
        if let Some(max) = schema.get("maxItems").and_then(Value::as_u64)
            && items.len() as u64 > max
        {
            return Err(format!(
                "{path}: {} items, at most {max} allowed",
                items.len()
            ));
        }
        if let Some(item) = schema.get("items") {
            for (i, v) in items.iter().enumerate() {
                at(item, v, &format!("{path}[{i}]"))?;
            }
        }
    }
    if let Some(fields) = value.as_object() {
        let properties = schema.get("properties").and_then(Value::as_object);
        for name in schema
            .get("required")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
            .filter_map(Value::as_str)
        {
            if !fields.contains_key(name) {
                return Err(format!("{path}: required field {name} is missing"));
            }
        }
        if let Some(properties) = properties {
            for (name, v) in fields {
                let Some(s) = properties.get(name) else {
                    return Err(format!("{path}: field {name} is not in the schema"));
                };
                at(s, v, &format!("{path}.{name}"))?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn names_the_first_field_that_breaks_the_schema() {
        let schema = json!({"type": "object", "required": ["a"], "properties": {
            "a": {"type": "array", "items": {"type": "integer", "minimum": 0}, "maxItems": 2},
            "k": {"oneOf": [{"const": 0}, {"const": 1}]}}});
        assert_eq!(check(&schema, &json!({"a": [1, 2], "k": 1})), Ok(()));
        assert_eq!(
            check(&schema, &json!({"a": [1, -2]})).unwrap_err(),
            "$.a[1]: -2 is below the minimum 0"
        );
        assert_eq!(
            check(&schema, &json!({"a": [1.5]})).unwrap_err(),
            "$.a[0]: expected integer, found 1.5"
        );
        assert_eq!(
            check(&schema, &json!({"k": 0})).unwrap_err(),
            "$: required field a is missing"
        );
        assert_eq!(
            check(&schema, &json!({"a": [], "b": 1})).unwrap_err(),
            "$: field b is not in the schema"
        );
        assert!(check(&schema, &json!({"a": [], "k": 2})).is_err());
        assert!(check(&schema, &json!({"a": [1, 2, 3]})).is_err());
    }
}
