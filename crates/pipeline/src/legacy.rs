//! `itertag-model/1`'s flat `verification` settings, read onto today's
//! [`VerifyParams`].
//!
//! That format wrote the search budget's and the gates' fields side by
//! side in one object, under today's names, fields added over time
//! optional. A field it lacks takes today's default, except two: no
//! `shape_evidence` means off (bundles written before it), and no
//! `null_part_sized` means the bundle's `f` was measured on points spread
//! over the whole image (so it is measured again). A bundle with no
//! `verification` at all takes today's settings. Fields of neither kind
//! are ignored, as that format's reader ignored them.

use serde_json::{Map, Value};

use crate::verify::VerifyParams;

/// A v1 bundle's verification settings, as today's.
#[derive(Debug)]
pub(crate) struct LegacyVerification {
    /// The settings.
    pub params: VerifyParams,
    /// Whether its `f` was measured on part-sized clutter (`null_part_sized`).
    pub null_part_sized: bool,
    /// Whether `shape_evidence` was spelled out.
    pub shape_evidence_given: bool,
}

/// Reads the `verification` object of an `itertag-model/1` index (`None`
/// or null: not there).
pub(crate) fn read_verification(value: Option<&Value>) -> Result<LegacyVerification, String> {
    let today = VerifyParams::default();
    let given = match value {
        None | Some(Value::Null) => {
            return Ok(LegacyVerification {
                params: today,
                null_part_sized: true,
                shape_evidence_given: false,
            });
        }
        Some(Value::Object(given)) => given,
        Some(_) => return Err("field `verification`: expected an object".into()),
    };
    let as_map = |v: Value| match v {
        Value::Object(m) => m,
        _ => Map::new(),
    };
    let mut json = as_map(serde_json::to_value(&today).map_err(|e| e.to_string())?);
    let mut search = as_map(json.remove("search").unwrap_or(Value::Null));
    let mut gates = as_map(json.remove("gates").unwrap_or(Value::Null));
    gates.insert("shape_evidence".into(), Value::Bool(false));
    let mut null_part_sized = false;
    for (key, v) in given {
        if key == "null_part_sized" {
            null_part_sized = v
                .as_bool()
                .ok_or("field `verification.null_part_sized`: expected true or false")?;
        } else if search.contains_key(key) {
            search.insert(key.clone(), v.clone());
        } else if gates.contains_key(key) && key != "confident_score" {
            gates.insert(key.clone(), v.clone());
        }
    }
    json.insert("search".into(), Value::Object(search));
    json.insert("gates".into(), Value::Object(gates));
    let params: VerifyParams = serde_json::from_value(Value::Object(json))
        .map_err(|e| format!("field `verification`: {e}"))?;
    Ok(LegacyVerification {
        params,
        null_part_sized,
        shape_evidence_given: given.contains_key("shape_evidence"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_v1_object_maps_field_for_field_and_keeps_its_own_two_defaults() {
        let v1 = serde_json::json!({
            "max_subsets": 7, "min_radius_px": 0.5, "null_admissible_rate": 0.2,
            "confident_score": 0.9, "some_old_field": 1
        });
        let read = read_verification(Some(&v1)).expect("v1");
        let mut want = VerifyParams::default();
        want.search.max_subsets = 7;
        want.gates.min_radius_px = 0.5;
        want.gates.null_admissible_rate = Some(0.2);
        want.gates.shape_evidence = false;
        assert_eq!(read.params, want);
        assert!(!read.null_part_sized);
        assert!(!read.shape_evidence_given);
        let none = read_verification(None).expect("none");
        assert_eq!(none.params, VerifyParams::default());
        assert!(none.null_part_sized);
        let bad = read_verification(Some(&serde_json::json!({"max_subsets": "many"})));
        assert!(bad.expect_err("refused").contains("verification"));
    }
}
