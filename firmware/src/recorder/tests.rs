//! The recorder writes what Foxglove reads: the MCAP read back with the `mcap` crate.

use std::collections::BTreeMap;
use std::time::Duration;

use hestia_core::{CameraPose, Vec3};

use super::*;
use crate::camera_source::DepthFrame;
use crate::fallback::{Planned, PlannerWithFallback};
use crate::planners::{G, PlannerName};

fn frame(seq: u32) -> DepthFrame {
    // Big enough that the views, not the file's summary, make most of the file.
    let (w, h) = (64u32, 48u32);
    let n = (w * h) as usize;
    DepthFrame {
        seq,
        timestamp_us: 1_000 * u64::from(seq),
        clock: crate::camera_source::StampClock::Vehicle,
        width: w,
        height: h,
        depth: (0..n).map(|i| i as f32 * 0.25).collect(),
        gray: (0..n).map(|i| i as u8).collect(),
    }
}

fn settings(dir: &std::path::Path) -> RecorderSettings {
    RecorderSettings {
        directory: dir.to_path_buf(),
        max_bytes: 1 << 30,
        min_free_bytes: 0,
        cloud: None,
    }
}

fn grid(view: usize) -> Box<hestia_core::VoxelGrid<G>> {
    let bounds =
        hestia_core::SceneBox::new(Vec3::new(-5.0, -5.0, 0.0), Vec3::new(5.0, 5.0, 10.0)).unwrap();
    let mut g = Box::new(hestia_core::VoxelGrid::new(bounds));
    g.set([view, 2, 3], 0.5 + view as f32, 0b101);
    g
}

fn plan(view: usize) -> PlanRecord {
    let planner = PlannerWithFallback::build(PlannerName::Frontier, 1, None);
    let planned = Planned {
        viewpoint: hestia_core::planner::Viewpoint {
            position: Vec3::new(0.1 * view as f32, -5.0, 4.0),
            look_at: Vec3::zeros(),
        },
        guarded: false,
        fell_back: None,
    };
    let from = CameraPose::new(Vec3::new(1.0, 2.0, 3.0), 0.5, 0.3).unwrap();
    PlanRecord::new(view, &planner, &from, &Ok(planned), 0.01)
}

/// View `v`'s pose; view 2's frame is rolled (a body-mounted camera), the others are
/// their 5-DoF views.
fn posed(v: usize) -> crate::mount::Posed {
    let pose = CameraPose::new(Vec3::new(1.0, 2.0, 3.0 + v as f32 / 3.0), 0.5, 0.3).unwrap();
    let mut p = crate::mount::Posed::from(&pose);
    if v == 2 {
        let roll = nalgebra::Rotation3::from_axis_angle(&Vec3::z_axis(), 0.3);
        p.frame.rotation *= roll.into_inner();
    }
    p
}

const MODEL: &[u8] = b"not really ONNX, but attached byte for byte";

fn mission(r: &Recorder, views: usize, model: Option<&std::path::Path>) {
    r.record(Record::MissionStart {
        metadata: vec![("model_sha256".into(), "ab".repeat(32))],
        model: model.map(std::path::Path::to_path_buf),
    });
    for v in 1..=views {
        r.record(Record::Capture {
            view: v,
            pose: posed(v),
            frame: frame(v as u32),
            grid: grid(v),
        });
        r.record(Record::Plan(plan(v)));
        r.record(Record::Setpoint {
            position: Vec3::new(1.0, 2.0, 3.0),
            yaw: 0.1,
            vehicle: Vec3::new(1.0, 2.0, 2.9),
            vehicle_yaw: 0.12,
        });
        r.record(Record::Mavlink {
            inbound: true,
            bytes: vec![0xfd, 1, 2],
        });
    }
    r.record(Record::MissionEnd {
        report: "{\"ok\":true}".into(),
    });
}

fn read(path: &std::path::Path) -> (BTreeMap<String, (String, usize)>, usize) {
    let bytes = std::fs::read(path).unwrap();
    let mut per_topic: BTreeMap<String, (String, usize)> = BTreeMap::new();
    let mut metadata = 0;
    for record in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Metadata(m) = record.unwrap() {
            assert_eq!(m.name, "hestia");
            metadata += m.metadata.len();
        }
    }
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m
            .channel
            .schema
            .as_ref()
            .map_or(String::new(), |s| s.name.clone());
        per_topic
            .entry(m.channel.topic.clone())
            .or_insert((schema, 0))
            .1 += 1;
    }
    (per_topic, metadata)
}

fn only_file(dir: &std::path::Path) -> std::path::PathBuf {
    let files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

#[test]
fn a_mission_is_one_file_in_foxgloves_schemas() {
    let d = tempfile::tempdir().unwrap();
    let r = Recorder::start(settings(d.path()));
    mission(&r, 3, None);
    drop(r);
    let (topics, metadata) = read(&only_file(d.path()));
    assert_eq!(metadata, 1);
    assert_eq!(
        topics["/camera/depth"],
        ("foxglove.RawImage".to_string(), 3)
    );
    assert_eq!(topics["/camera/gray"], ("foxglove.RawImage".to_string(), 3));
    assert_eq!(
        topics["/camera/pose"],
        ("foxglove.PoseInFrame".to_string(), 3)
    );
    assert_eq!(topics["/camera/capture"].1, 3);
    assert_eq!(topics["/grid"], ("foxglove.VoxelGrid".to_string(), 3));
    assert_eq!(topics["/planner/plan"].1, 3);
    assert_eq!(
        topics["/planner/scene"],
        ("foxglove.SceneUpdate".to_string(), 3)
    );
    assert_eq!(topics["/setpoint"], ("foxglove.PoseInFrame".to_string(), 3));
    assert_eq!(
        topics["/vehicle/pose"],
        ("foxglove.PoseInFrame".to_string(), 3)
    );
    assert_eq!(topics["/mavlink"].1, 3);
    // One capture event per view and the report at the end.
    assert_eq!(topics["/log"], ("foxglove.Log".to_string(), 4));
}

#[test]
fn a_cut_off_file_keeps_its_whole_views() {
    let d = tempfile::tempdir().unwrap();
    let r = Recorder::start(settings(d.path()));
    mission(&r, 5, None);
    drop(r);
    let path = only_file(d.path());
    let bytes = std::fs::read(&path).unwrap();
    // Cut inside the last views' data: the whole views before the cut survive.
    let cut = &bytes[..bytes.len() / 2];
    let options = mcap::read::Options::IgnoreEndMagic.into();
    let mut depth = 0;
    for m in mcap::MessageStream::new_with_options(cut, options).unwrap() {
        let Ok(m) = m else { break };
        if m.channel.topic == "/camera/depth" {
            depth += 1;
        }
    }
    assert!(
        (1..5).contains(&depth),
        "{depth} of 5 views in a file cut in half"
    );
}

#[test]
fn a_full_queue_drops_and_counts_never_blocks() {
    let d = tempfile::tempdir().unwrap();
    let r = Recorder::start(settings(d.path()));
    r.record(Record::MissionStart {
        metadata: vec![],
        model: None,
    });
    let t = std::time::Instant::now();
    for v in 0..5_000 {
        r.record(Record::Capture {
            view: v,
            pose: crate::mount::Posed::from(&CameraPose::new(Vec3::zeros(), 0.0, 0.0).unwrap()),
            frame: frame(1),
            grid: grid(1),
        });
    }
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "recording blocked the caller"
    );
    assert!(
        r.dropped() > 0,
        "5000 captures at once must overflow a {QUEUE}-deep queue"
    );
}

#[test]
fn past_the_size_cap_it_stops_and_says_so() {
    let d = tempfile::tempdir().unwrap();
    let r = Recorder::start(RecorderSettings {
        max_bytes: 64 * 48 * 5 + 100,
        ..settings(d.path())
    });
    mission(&r, 3, None);
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        matches!(r.status(), Status::Stopped(ref why) if why.contains("size cap")),
        "{:?}",
        r.status()
    );
    drop(r);
    let (topics, _) = read(&only_file(d.path()));
    assert_eq!(
        topics["/camera/depth"].1, 1,
        "stopped after the first capture"
    );
}

fn recorded(views: usize) -> (Vec<u8>, tempfile::TempDir) {
    let d = tempfile::tempdir().unwrap();
    let model = d.path().join("model.onnx");
    std::fs::write(&model, MODEL).unwrap();
    let out = d.path().join("rec");
    let r = Recorder::start(settings(&out));
    mission(&r, views, Some(&model));
    drop(r);
    (std::fs::read(only_file(&out)).unwrap(), d)
}

#[test]
fn the_reader_gives_back_exactly_what_was_recorded() {
    let (bytes, _d) = recorded(3);
    let rec = Recording::parse(&bytes).unwrap();
    assert_eq!(rec.truncated, None);
    assert_eq!(rec.meta("model_sha256"), Some("ab".repeat(32).as_str()));
    assert_eq!(rec.model.as_deref(), Some(MODEL));
    assert_eq!(rec.result.as_deref(), Some("{\"ok\":true}"));
    let captures: Vec<_> = rec.captures().collect();
    assert_eq!(captures.len(), 3);
    for (i, c) in captures.iter().enumerate() {
        let v = i + 1;
        assert_eq!(c.frame, frame(v as u32));
        assert_eq!(c.capture.view, v);
        // Bit for bit, the rolled frame's rotation too.
        assert_eq!(c.capture.posed(), posed(v));
        assert_eq!(c.capture.rotation_bits.is_some(), v == 2);
        assert_eq!(c.grid, schema::grid_cells(&grid(v)));
        assert_eq!(
            schema::first_grid_difference(&c.grid, &schema::grid_cells(&grid(v))),
            None
        );
    }
    // The grids of views 1 and 2 differ at the voxel each set.
    assert_eq!(
        schema::first_grid_difference(&captures[0].grid, &captures[1].grid),
        Some([1, 2, 3])
    );
    let plans: Vec<_> = rec.plans().cloned().collect();
    assert_eq!(plans, (1..=3).map(plan).collect::<Vec<_>>());
    // Captures and plans alternate, as recorded.
    assert!(matches!(rec.steps[0], Step::Capture(_)));
    assert!(matches!(rec.steps[1], Step::Plan(_)));
}

#[test]
fn what_is_not_a_recording_is_said_so() {
    assert!(matches!(
        Recording::parse(b"{\"views\": []}"),
        Err(ReadError::NotMcap(_))
    ));
    assert!(matches!(Recording::parse(b""), Err(ReadError::NotMcap(_))));
    // An MCAP file of someone else's: no `hestia` metadata.
    let mut other = Vec::new();
    let mut w = mcap::Writer::new(std::io::Cursor::new(&mut other)).unwrap();
    w.finish().unwrap();
    drop(w);
    assert!(matches!(
        Recording::parse(&other),
        Err(ReadError::NoMetadata)
    ));
}

#[test]
fn a_file_cut_anywhere_reads_as_a_prefix_and_says_it_was_cut() {
    let (bytes, _d) = recorded(4);
    let whole = Recording::parse(&bytes).unwrap();
    let mut rng = hestia_core::rng::SplitMix64::new(7);
    let mut seen_partial = false;
    for _ in 0..60 {
        let cut = rng.below(bytes.len() as u64) as usize;
        match Recording::parse(&bytes[..cut]) {
            // Cut before the metadata: nothing to replay, said clearly.
            Err(e) => assert!(
                matches!(e, ReadError::NotMcap(_) | ReadError::NoMetadata),
                "cut at {cut}: {e}"
            ),
            Ok(r) => {
                assert!(r.truncated.is_some(), "cut at {cut} not reported");
                assert!(r.steps.len() <= whole.steps.len());
                assert_eq!(r.steps[..], whole.steps[..r.steps.len()], "cut at {cut}");
                seen_partial |= !r.steps.is_empty() && r.steps.len() < whole.steps.len();
            }
        }
    }
    assert!(seen_partial, "no cut kept some views but not all");
}

#[test]
fn the_end_of_mission_cloud_is_written_beside_the_recording() {
    let d = tempfile::tempdir().unwrap();
    let k = hestia_core::Intrinsics {
        width: 64,
        height: 48,
        fx: 40.0,
        fy: 40.0,
        cx: 32.0,
        cy: 24.0,
        min_range: 0.1,
        max_range: 2000.0,
    };
    let scene =
        hestia_core::SceneBox::new(Vec3::new(-1e3, -1e3, -1e3), Vec3::new(1e3, 1e3, 1e3)).unwrap();
    let r = Recorder::start(RecorderSettings {
        cloud: Some(cloud::CloudSettings::new(0.05, k, scene)),
        ..settings(d.path())
    });
    mission(&r, 3, None);
    drop(r);
    let mut files: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().into_string().unwrap())
        .collect();
    files.sort();
    assert_eq!(files.len(), 2, "{files:?}");
    assert!(files[0].ends_with(".cloud.ply") && files[1].ends_with(".mcap"));
    assert_eq!(
        files[0].trim_end_matches(".cloud.ply"),
        files[1].trim_end_matches(".mcap")
    );
    let ply = std::fs::read(d.path().join(&files[0])).unwrap();
    let elements = hestia_reconstruct::ply::read(ply.as_slice()).unwrap();
    // Every return of three frames (depth i / 4 m at pixel i: all but pixel 0 in range).
    assert!(elements[0].count > 1000, "{} points", elements[0].count);
}
