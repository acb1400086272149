//! `truth.json`, the one definition of its format: `ssgrasp scene` writes it (simulation only),
//! the reconstruction's truth check and the labeller's true geometry read it.

use crate::error::{write_atomic, Error, Result};
use crate::math::{iso_from_rows, iso_to_rows, Iso3};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::Value;
use std::path::Path;

/// Name of the truth file in a capture directory.
pub const TRUTH_JSON: &str = "truth.json";

/// The scene as it was captured: the table slab and the objects on it at their settled poses.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TruthFile {
    /// Scene name (informational; empty when absent).
    #[serde(default)]
    pub scene: String,
    /// Arrangement seed (informational).
    #[serde(default)]
    pub seed: u64,
    /// The table slab.
    pub table: TableRecord,
    /// The objects on the table after settling.
    pub objects: Vec<ObjectRecord>,
    /// Objects that fell off the table while settling and were removed (informational).
    #[serde(default)]
    pub fell_off: Vec<FellOff>,
    /// Views planned (informational).
    #[serde(default)]
    pub views_planned: usize,
    /// Planned views that were unreachable or refused (informational).
    #[serde(default)]
    pub views_unreachable: usize,
}

/// The table slab of `truth.json` (m; written as the f64 widening of each f32, keys sorted).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TableRecord {
    /// Centre of the top face in x, y.
    #[serde(serialize_with = "pair_as_f64")]
    pub center: [f32; 2],
    /// Full extent in x, y.
    #[serde(serialize_with = "pair_as_f64")]
    pub size: [f32; 2],
    /// Slab thickness below the top.
    #[serde(serialize_with = "as_f64")]
    pub thickness: f32,
    /// Height of the table top.
    #[serde(serialize_with = "as_f64")]
    pub top_z: f32,
}

/// One object of `truth.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectRecord {
    /// Object id in the scene (1, 2, …).
    pub id: u32,
    /// Library name.
    pub name: String,
    /// Category, lower case (informational).
    #[serde(default)]
    pub category: String,
    /// Library split, lower case (informational).
    #[serde(default)]
    pub split: String,
    /// Settled pose (a row-major 4×4 rigid transform in the file).
    #[serde(rename = "T_world_object", with = "pose_rows")]
    pub pose: Iso3,
    /// The object's mesh, relative to the capture directory (`meshes/NN_name.obj`).
    pub mesh: String,
}

impl Default for ObjectRecord {
    fn default() -> Self {
        ObjectRecord {
            id: 0,
            name: String::new(),
            category: String::new(),
            split: String::new(),
            pose: Iso3::identity(),
            mesh: String::new(),
        }
    }
}

/// An object that fell off the table while settling.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FellOff {
    /// Object id.
    pub id: u32,
    /// Library name.
    pub name: String,
}

impl TruthFile {
    /// Reads `dir/truth.json`; `Ok(None)` when there is none (real captures).
    pub fn load(dir: &Path) -> Result<Option<TruthFile>> {
        let path = dir.join(TRUTH_JSON);
        if !path.exists() {
            return Ok(None);
        }
        TruthFile::read(&path).map(Some)
    }

    /// Reads a truth file; an error names the file and the field (`objects[2].T_world_object: …`).
    pub fn read(path: &Path) -> Result<TruthFile> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let v: Value =
            serde_json::from_str(&text).map_err(|e| Error::parse(path, e.to_string()))?;
        TruthFile::deserialize(&v).map_err(|e| Error::parse(path, field_error(&v, &e)))
    }

    /// Writes the file atomically (pretty JSON).
    pub fn write(&self, path: &Path) -> Result<()> {
        let text =
            serde_json::to_string_pretty(self).map_err(|e| Error::parse(path, e.to_string()))?;
        write_atomic(path, text.as_bytes())
    }
}

/// The message of a failed read of `v`, naming the field at fault.
fn field_error(v: &Value, e: &serde_json::Error) -> String {
    if let Some(m) = v.get("table").and_then(why::<TableRecord>) {
        return format!("table{m}");
    }
    if let Some(Value::Array(objects)) = v.get("objects") {
        for (i, o) in objects.iter().enumerate() {
            if let Some(m) = why::<ObjectRecord>(o) {
                return format!("objects[{i}]{m}");
            }
        }
    }
    if let Some(Value::Array(fell)) = v.get("fell_off") {
        for (i, o) in fell.iter().enumerate() {
            if let Some(m) = why::<FellOff>(o) {
                return format!("fell_off[{i}]{m}");
            }
        }
    }
    match why::<TruthFile>(v) {
        Some(m) => m.trim_start_matches(['.', ':', ' ']).to_string(),
        None => e.to_string(),
    }
}

/// Why `v` is not a `T` (`None` when it is one): `.field: error` for the first field of `T`
/// whose value in `v` fails (put into a default `T`), else `: error`.
fn why<T: Default + Serialize + DeserializeOwned>(v: &Value) -> Option<String> {
    let err = T::deserialize(v).err()?;
    if let (Value::Object(given), Ok(Value::Object(base))) = (v, serde_json::to_value(T::default()))
    {
        for key in base.keys() {
            let mut probe = base.clone();
            match given.get(key) {
                Some(x) => probe.insert(key.clone(), x.clone()),
                None => probe.remove(key),
            };
            if let Err(e) = T::deserialize(Value::Object(probe)) {
                return Some(format!(".{key}: {e}"));
            }
        }
    }
    Some(format!(": {err}"))
}

fn as_f64<S: Serializer>(v: &f32, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_f64(*v as f64)
}

fn pair_as_f64<S: Serializer>(v: &[f32; 2], s: S) -> std::result::Result<S::Ok, S::Error> {
    [v[0] as f64, v[1] as f64].serialize(s)
}

/// A pose as its row-major 4×4 matrix, checked to be rigid when read.
mod pose_rows {
    use super::*;

    pub fn serialize<S: Serializer>(pose: &Iso3, s: S) -> std::result::Result<S::Ok, S::Error> {
        iso_to_rows(pose).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<Iso3, D::Error> {
        let rows = <[[f32; 4]; 4]>::deserialize(d)?;
        iso_from_rows(&rows).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec3;

    fn sample() -> TruthFile {
        TruthFile {
            scene: "pile".into(),
            seed: 3,
            table: TableRecord {
                center: [0.5, 0.1],
                size: [0.6, 0.7],
                thickness: 0.05,
                top_z: 0.0,
            },
            objects: vec![ObjectRecord {
                id: 1,
                name: "mug".into(),
                category: "cylinder".into(),
                split: "data".into(),
                pose: Iso3::translation(0.5, 0.0, 0.04),
                mesh: "meshes/01_mug.obj".into(),
            }],
            fell_off: vec![FellOff {
                id: 2,
                name: "box".into(),
            }],
            views_planned: 12,
            views_unreachable: 1,
        }
    }

    #[test]
    fn round_trip_and_table_written_as_f64() {
        let dir = std::env::temp_dir().join(format!("ssgrasp-truthfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let t = sample();
        t.write(&dir.join(TRUTH_JSON)).unwrap();
        assert_eq!(TruthFile::load(&dir).unwrap(), Some(t));
        let text = std::fs::read_to_string(dir.join(TRUTH_JSON)).unwrap();
        assert!(text.contains("\"center\": [\n      0.5,\n      0.10000000149011612\n    ]"));
        assert!(text.contains("\"thickness\": 0.05000000074505806,\n    \"top_z\": 0.0\n"));
        // Only the table and the objects are needed.
        std::fs::write(
            dir.join(TRUTH_JSON),
            r#"{"table": {"top_z": 0.0, "center": [0.5, 0.0], "size": [0.6, 0.6], "thickness": 0.05},
                "objects": [{"id": 1, "name": "mug", "mesh": "m.obj",
                  "T_world_object": [[1,0,0,0.5],[0,1,0,0],[0,0,1,0.04],[0,0,0,1]]}]}"#,
        )
        .unwrap();
        let t = TruthFile::load(&dir).unwrap().unwrap();
        assert_eq!(
            t.objects[0].pose.translation.vector,
            Vec3::new(0.5, 0.0, 0.04)
        );
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(TruthFile::load(&dir).unwrap(), None);
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        let dir = std::env::temp_dir().join(format!("ssgrasp-truthbad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = serde_json::to_value(sample()).unwrap();
        let check = |edit: &dyn Fn(&mut Value), want: &str| {
            let mut v = good.clone();
            edit(&mut v);
            std::fs::write(dir.join(TRUTH_JSON), v.to_string()).unwrap();
            let e = TruthFile::load(&dir).unwrap_err().to_string();
            assert!(
                e.contains(TRUTH_JSON) && e.contains(want),
                "{e} (want {want})"
            );
        };
        check(
            &|v| v["objects"][0]["T_world_object"][0][0] = 2.0.into(),
            "objects[0].T_world_object: rotation part is not orthonormal",
        );
        check(
            &|v| v["objects"][0]["T_world_object"][1] = serde_json::json!([0, 1, 0]),
            "objects[0].T_world_object: invalid length 3",
        );
        check(
            &|v| v["objects"][0]["name"] = 5.into(),
            "objects[0].name: invalid type",
        );
        check(
            &|v| {
                v["objects"][0].as_object_mut().unwrap().remove("mesh");
            },
            "objects[0].mesh: missing field `mesh`",
        );
        check(
            &|v| {
                v["table"].as_object_mut().unwrap().remove("top_z");
            },
            "table.top_z: missing field `top_z`",
        );
        check(
            &|v| v["table"]["size"] = "big".into(),
            "table.size: invalid type",
        );
        check(&|v| v["fell_off"][0]["id"] = (-1).into(), "fell_off[0].id:");
        check(&|v| v["seed"] = "x".into(), "seed: invalid type");
        check(
            &|v| {
                v.as_object_mut().unwrap().remove("objects");
            },
            "objects: missing field `objects`",
        );
        std::fs::write(dir.join(TRUTH_JSON), "{\"table\": ").unwrap();
        let e = TruthFile::load(&dir).unwrap_err().to_string();
        assert!(e.contains(TRUTH_JSON) && e.contains("line 1"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
