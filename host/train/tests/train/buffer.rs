//! The replay's compact storage (`hestia_train::buffer`).

use hestia_core::grid::{Face, LOGODDS_HIT};
use hestia_core::observation::{grid_tensor_len, write_grid_tensor};
use hestia_core::{SceneBox, VoxelGrid};
use hestia_train::buffer::Compactor;
use hestia_train::env::Obs;

#[test]
fn compaction_is_lossless_on_contract_tensors() {
    let mut g = VoxelGrid::<6>::new(SceneBox::default());
    g.set([1, 2, 3], LOGODDS_HIT, Face::PosY.bit() | Face::NegZ.bit());
    g.set([5, 0, 1], -0.3, Face::PosX.bit());
    let mut grid = vec![0.0; grid_tensor_len::<6>()];
    write_grid_tensor(&g, &mut grid).unwrap();
    let o = Obs {
        grid,
        image: vec![0.25; 4],
        pose: [0.1; 6],
        candidates: vec![0.5, -0.25, 1.0],
        valid: 1,
        gt_look_at: Some([0.5; 3]),
    };
    let mut c = Compactor::default();
    let small = c.compact(&o).unwrap();
    assert_eq!(small.expand(), o);
    let mut bytes = Vec::new();
    small.write(&mut bytes).unwrap();
    let back = c.clone().read(&mut &bytes[..]).unwrap();
    assert_eq!(back.expand(), o, "a record reads back exactly");
    assert!(
        Compactor::with_grid(6).read(&mut &bytes[..]).is_err(),
        "no encoding for 6"
    );
    assert!(
        c.read(&mut &bytes[..bytes.len() - 1]).is_err(),
        "truncated record"
    );
    let mut bad = o.clone();
    bad.grid[5 * 216] = 0.5;
    assert!(c.compact(&bad).is_none());
}
