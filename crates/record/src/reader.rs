//! Reading a recording back with Rerun's own loader (the viewer's `StoreBundle::from_rrd`
//! over the SDK's decoder), to check what a file holds.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use re_chunk::{Chunk, ChunkComponentSlicer};
use re_entity_db::{EntityDb, StoreBundle};
use re_log_channel::LogSource;
use re_sdk::{StoreKind, TimelineName};
use re_sdk_types::archetypes::{
    Clear, Ellipsoids3D, Points3D, Scalars, TextDocument, TextLog, Transform3D,
};

use re_sdk_types::blueprint::archetypes::ViewBlueprint;

use crate::error::{one_line, RecordError, Result};
use crate::layout;

/// An ellipsoid as logged: its centre and its half-sizes along its axes.
pub type Ellipsoid = ([f32; 3], [f32; 3]);

/// A recording file, loaded the way the viewer loads it.
pub struct LoadedRecording {
    path: PathBuf,
    bundle: StoreBundle,
}

impl LoadedRecording {
    /// Decodes an `.rrd` file into its recording and blueprint stores.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let read_err = |reason: String| RecordError::Read {
            path: path.to_path_buf(),
            reason,
        };
        let file = std::fs::File::open(path).map_err(|e| read_err(one_line(e)))?;
        let bundle = StoreBundle::from_rrd(
            std::io::BufReader::new(file),
            &LogSource::File {
                path: path.to_path_buf(),
            },
        )
        .map_err(|e| read_err(one_line(e)))?;
        let me = Self {
            path: path.to_path_buf(),
            bundle,
        };
        let n = me.stores(StoreKind::Recording).count();
        if n != 1 {
            return Err(read_err(format!("expected one recording, found {n}")));
        }
        Ok(me)
    }

    fn stores(&self, kind: StoreKind) -> impl Iterator<Item = &EntityDb> {
        self.bundle
            .entity_dbs()
            .filter(move |db| db.store_kind() == kind)
    }

    fn recording(&self) -> &EntityDb {
        // `open` checked that there is exactly one
        self.stores(StoreKind::Recording)
            .next()
            .unwrap_or_else(|| unreachable!("checked in open: {}", self.path.display()))
    }

    fn chunks(db: &EntityDb) -> Vec<Arc<Chunk>> {
        db.storage_engine()
            .store()
            .iter_physical_chunks()
            .cloned()
            .collect()
    }

    /// Every entity path the recording logs data to, sorted (`/robot/trunk`, ...).
    pub fn entity_paths(&self) -> Vec<String> {
        let mut out: BTreeSet<String> = BTreeSet::new();
        for c in Self::chunks(self.recording()) {
            out.insert(c.entity_path().to_string());
        }
        out.into_iter().collect()
    }

    /// The range of `sim_time` (s) over the recording's temporal data.
    pub fn sim_time_range_s(&self) -> Option<(f64, f64)> {
        let r = self
            .recording()
            .time_range_for(&TimelineName::from(layout::SIM_TIME))?;
        Some((r.min().as_f64() * 1e-9, r.max().as_f64() * 1e-9))
    }

    /// The range of the `step` sequence.
    pub fn step_range(&self) -> Option<(i64, i64)> {
        let r = self
            .recording()
            .time_range_for(&TimelineName::from(layout::STEP))?;
        Some((r.min().as_i64(), r.max().as_i64()))
    }

    /// The rows of `entity` holding `component`, by step, each decoded by the slicer
    /// `S` (e.g. `f64` for scalars, `[f32; 3]` for positions) and mapped by `map`.
    fn rows<S, T>(
        &self,
        entity: &str,
        component: re_sdk::ComponentIdentifier,
        map: impl for<'a> Fn(S::Item<'a>) -> T,
    ) -> Vec<(i64, T)>
    where
        S: ChunkComponentSlicer,
    {
        let step = TimelineName::from(layout::STEP);
        let mut out = Vec::new();
        for c in Self::chunks(self.recording()) {
            if c.entity_path().to_string() != entity {
                continue;
            }
            let idx = c.iter_component_indices(step, component);
            let vals = c.iter_slices::<S>(component);
            for ((t, _), v) in idx.zip(vals) {
                out.push((t.as_i64(), map(v)));
            }
        }
        out.sort_by_key(|r| r.0);
        out
    }

    /// A scalar series, `(step, value)` in step order.
    pub fn scalars(&self, entity: &str) -> Vec<(i64, f64)> {
        self.rows::<f64, _>(entity, Scalars::descriptor_scalars().component, |v| {
            v.first().copied()
        })
        .into_iter()
        .filter_map(|(t, v)| v.map(|x| (t, x)))
        .collect()
    }

    /// Steps at which `entity` shows a point marker (`Points3D`), with its labels.
    pub fn markers(&self, entity: &str) -> Vec<(i64, Vec<String>)> {
        let positions: BTreeSet<i64> = self
            .rows::<[f32; 3], _>(entity, Points3D::descriptor_positions().component, |v| {
                v.len()
            })
            .into_iter()
            .filter(|(_, n)| *n > 0)
            .map(|(t, _)| t)
            .collect();
        let labels: BTreeMap<i64, Vec<String>> = self
            .rows::<String, _>(entity, Points3D::descriptor_labels().component, strings)
            .into_iter()
            .collect();
        positions
            .into_iter()
            .map(|t| (t, labels.get(&t).cloned().unwrap_or_default()))
            .collect()
    }

    /// The transforms logged to `entity` (relative to its parent entity), by step:
    /// translation and rotation quaternion `[x, y, z, w]`.
    pub fn transforms(&self, entity: &str) -> Vec<(i64, [f32; 3], [f32; 4])> {
        let first = |v: &[[f32; 3]]| v.first().copied();
        let t: BTreeMap<i64, Option<[f32; 3]>> = self
            .rows::<[f32; 3], _>(
                entity,
                Transform3D::descriptor_translation().component,
                first,
            )
            .into_iter()
            .collect();
        self.rows::<[f32; 4], _>(
            entity,
            Transform3D::descriptor_quaternion().component,
            |v| v.first().copied(),
        )
        .into_iter()
        .filter_map(|(step, q)| Some((step, (*t.get(&step)?)?, q?)))
        .collect()
    }

    /// The ellipsoids (`Ellipsoids3D`) logged to `entity`, by step (static data at the
    /// static time): their centres and half-sizes, in the entity's frame.
    pub fn ellipsoids(&self, entity: &str) -> Vec<(i64, Vec<Ellipsoid>)> {
        let centres: BTreeMap<i64, Vec<[f32; 3]>> = self
            .rows::<[f32; 3], _>(
                entity,
                Ellipsoids3D::descriptor_centers().component,
                |v: &[[f32; 3]]| v.to_vec(),
            )
            .into_iter()
            .collect();
        self.rows::<[f32; 3], _>(
            entity,
            Ellipsoids3D::descriptor_half_sizes().component,
            |v: &[[f32; 3]]| v.to_vec(),
        )
        .into_iter()
        .map(|(step, sizes)| {
            let c = centres.get(&step).cloned().unwrap_or_default();
            (step, c.into_iter().zip(sizes).collect())
        })
        .collect()
    }

    /// Steps at which `entity` was cleared.
    pub fn clears(&self, entity: &str) -> Vec<i64> {
        self.rows::<bool, _>(entity, Clear::descriptor_is_recursive().component, |_| ())
            .into_iter()
            .map(|(t, _)| t)
            .collect()
    }

    /// Text log lines of `entity`, by step.
    pub fn text_log(&self, entity: &str) -> Vec<(i64, String)> {
        self.texts(entity, TextLog::descriptor_text().component)
    }

    /// Text documents logged to `entity`, by step.
    pub fn text_documents(&self, entity: &str) -> Vec<(i64, String)> {
        self.texts(entity, TextDocument::descriptor_text().component)
    }

    fn texts(&self, entity: &str, component: re_sdk::ComponentIdentifier) -> Vec<(i64, String)> {
        self.rows::<String, _>(entity, component, strings)
            .into_iter()
            .flat_map(|(t, v)| v.into_iter().map(move |s| (t, s)))
            .collect()
    }

    /// A text field of a recording property (`/__properties/<property>`), e.g.
    /// `property("astrodog", "scenario_file")`.
    pub fn property(&self, property: &str, field: &str) -> Option<String> {
        let entity = re_sdk::EntityPath::properties()
            .join(&layout::path([property]))
            .to_string();
        for c in Self::chunks(self.recording()) {
            if c.entity_path().to_string() != entity {
                continue;
            }
            for (id, _) in c.components().iter() {
                if id.as_str() == field {
                    if let Some(v) = c.iter_slices::<String>(*id).flatten().next() {
                        return Some(v.to_string());
                    }
                }
            }
        }
        None
    }

    /// The recording's name, as the viewer lists it.
    pub fn name(&self) -> Option<String> {
        self.recording()
            .recording_info_property::<re_sdk_types::components::Name>(
                re_sdk::RecordingInfo::descriptor_name().component,
            )
            .map(|n| n.to_string())
    }

    /// Class identifiers of the views in the recording's blueprint (`3D`,
    /// `TimeSeries`, ...), one entry a view.
    pub fn blueprint_views(&self) -> Vec<String> {
        let class = ViewBlueprint::descriptor_class_identifier();
        let mut out = Vec::new();
        for db in self.stores(StoreKind::Blueprint) {
            for c in Self::chunks(db) {
                for v in c.iter_slices::<String>(class.component) {
                    out.extend(v.into_iter().map(|s| s.to_string()));
                }
            }
        }
        out
    }
}

fn strings<S: ToString>(v: Vec<S>) -> Vec<String> {
    v.into_iter().map(|s| s.to_string()).collect()
}
