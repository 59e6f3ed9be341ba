//! Enhanced (and Legacy Converted Enhanced) CT and MR images: one file of many frames, each
//! placed by its functional groups (PS3.3 C.7.6.16): a frame's own item of the
//! PerFrameFunctionalGroupsSequence first, then the SharedFunctionalGroupsSequence. Each frame
//! becomes a [`Slice`] of its file, so the series checks (one grid, order along the normal,
//! even spacing, no tilt, no missing frame) apply to frames as to files.

use std::collections::BTreeSet;

use dicom_core::dictionary::{DataDictionary, DataDictionaryEntry};
use dicom_core::Tag;
use dicom_dictionary_std::StandardDataDictionary;
use dicom_object::InMemDicomObject;

use super::header::{placed, Fields};
use super::*;

/// The frames of an enhanced image whose top-level attributes are `f`; `template` holds what
/// every frame shares (series, pixel format).
pub(super) fn frames(f: &Fields, template: Slice) -> Result<Vec<Slice>> {
    let bad = |m: String| Error::format(f.path, m);
    let count = f
        .uint(tags::NUMBER_OF_FRAMES, "NumberOfFrames")?
        .unwrap_or(1) as usize;
    let per_frame = items(f.obj, tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE).unwrap_or(&[]);
    if per_frame.len() != count {
        return Err(bad(format!(
            "PerFrameFunctionalGroupsSequence has {} items for NumberOfFrames {count}",
            per_frame.len()
        )));
    }
    if let Some(orgs) = items(f.obj, tags::DIMENSION_ORGANIZATION_SEQUENCE) {
        if orgs.len() > 1 {
            return Err(bad(format!(
                "holds {} dimension organisations (DimensionOrganizationSequence): several \
                 volumes in one file are not read",
                orgs.len()
            )));
        }
    }
    let shared = items(f.obj, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE).and_then(|i| i.first());
    let empty = InMemDicomObject::new_empty();
    let (mut stacks, mut times) = (BTreeSet::new(), BTreeSet::new());
    let mut out = Vec::with_capacity(count);
    for (i, frame) in per_frame.iter().enumerate() {
        // The item of the functional group `seq` that applies to this frame.
        let group = |seq: Tag| {
            let first = |obj| items(obj, seq).and_then(|i| i.first());
            first(frame).or_else(|| shared.and_then(first))
        };
        let fields = |obj| Fields {
            obj,
            path: f.path,
            frame: Some(i),
        };
        let need = |seq: Tag, name: &str| {
            group(seq).map(fields).ok_or_else(|| {
                bad(format!(
                    "frame {}: has no {name} (per-frame or shared)",
                    i + 1
                ))
            })
        };
        let position = need(tags::PLANE_POSITION_SEQUENCE, "PlanePositionSequence")?;
        let orientation = need(tags::PLANE_ORIENTATION_SEQUENCE, "PlaneOrientationSequence")?;
        let measures = need(tags::PIXEL_MEASURES_SEQUENCE, "PixelMeasuresSequence")?;
        // Without a PixelValueTransformationSequence the stored values are the values.
        let values = fields(group(tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE).unwrap_or(&empty));
        if let Some(content) = group(tags::FRAME_CONTENT_SEQUENCE).map(fields) {
            if let Some(id) = content.text(tags::STACK_ID, "StackID")? {
                stacks.insert(id);
            }
            if let Some(t) = content.uint(tags::TEMPORAL_POSITION_INDEX, "TemporalPositionIndex")? {
                times.insert(t);
            }
        }
        let mut slice = template.clone();
        (slice.frame, slice.frames) = (Some(i), count);
        out.push(placed(
            [&position, &orientation, &measures, &values],
            slice,
        )?);
    }
    if stacks.len() > 1 {
        let ids: Vec<&str> = stacks.iter().map(String::as_str).collect();
        return Err(bad(format!(
            "holds {} stacks (StackID {}): several volumes in one file are not read",
            stacks.len(),
            ids.join(", ")
        )));
    }
    if times.len() > 1 {
        return Err(bad(format!(
            "holds frames at {} temporal positions (TemporalPositionIndex): a 4-D series is not \
             read",
            times.len()
        )));
    }
    // Frames that share a position are of several volumes (echoes, phases, b-values): said with
    // the dimensions the file declares its frames vary along.
    let mut places: Vec<[u64; 3]> = out.iter().map(|s| s.position.map(f64::to_bits)).collect();
    places.sort_unstable();
    places.dedup();
    if places.len() < out.len() {
        return Err(bad(format!(
            "holds {} frames at {} positions (its dimensions: {}): several volumes in one file \
             are not read",
            out.len(),
            places.len(),
            dimensions(f)
        )));
    }
    Ok(out)
}

/// The items of the sequence `tag` of `obj`.
fn items(obj: &InMemDicomObject, tag: Tag) -> Option<&[InMemDicomObject]> {
    obj.element_opt(tag).ok().flatten().and_then(|e| e.items())
}

/// The attributes a file's DimensionIndexSequence says its frames vary along, by keyword.
fn dimensions(f: &Fields) -> String {
    let names: Vec<String> = f
        .obj
        .element_opt(tags::DIMENSION_INDEX_SEQUENCE)
        .ok()
        .flatten()
        .and_then(|e| e.items())
        .unwrap_or(&[])
        .iter()
        .filter_map(|d| {
            let tag = d
                .element_opt(tags::DIMENSION_INDEX_POINTER)
                .ok()
                .flatten()?
                .value()
                .to_tag()
                .ok()?;
            Some(StandardDataDictionary.by_tag(tag).map_or_else(
                || format!("({:04X},{:04X})", tag.0, tag.1),
                |e| e.alias().to_string(),
            ))
        })
        .collect();
    if names.is_empty() {
        "none declared".into()
    } else {
        names.join(", ")
    }
}
