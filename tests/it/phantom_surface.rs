//! Ground truth from phantoms, end to end: the multi-label surface of every organ's phantom
//! has every template class, walls shared exactly, no self-intersections, and each part's
//! closed surface voxelises back onto its label with Dice ≥ 0.97; phantoms have no gaps.

use printmesh::phantom::{OrganPhantom, PhantomOptions, generate};
use printmesh::reconstruct::part_dice;
use printmesh::surface::{Connectivity, LabelSpec, dice, extract, gaps, voxelise_part};
use printmesh::template::{Organ, Template};
use printmesh::volume::LabelVolume;

#[test]
fn phantom_surfaces_match_templates_and_labels() {
    for organ in Organ::ALL {
        for seed in [3, 41] {
            let phantom = generate(organ, seed, &PhantomOptions::default()).unwrap();
            let spec = LabelSpec::from_named(organ.parts());
            let mesh = extract(&phantom.labels, &spec).unwrap();
            let report = mesh.quality();
            assert!(
                report.is_valid(),
                "{} seed {seed}: {:?}",
                organ.name(),
                report.problems()
            );
            // Every class of the unified template (parts AND walls) is present in the ground
            // truth, under the same name.
            let template = Template::preset(organ, 0).unwrap();
            for class in &template.mesh.classes.classes {
                let id = mesh
                    .classes
                    .id_of(&class.name)
                    .unwrap_or_else(|| panic!("{}: no class {}", organ.name(), class.name));
                assert!(
                    !mesh.faces_of_class(id).is_empty(),
                    "{} seed {seed}: {} is empty",
                    organ.name(),
                    class.name
                );
            }
            // The reconstruction's Dice report on this mesh: its mesh column must be the Dice
            // computed here part by part, and the segmentation column (the labels themselves)
            // exactly 1.
            let reported = part_dice(&mesh, &phantom.labels, &phantom.labels).unwrap();
            assert_eq!(reported.len(), organ.parts().len());
            let elsewhere = LabelVolume::new([2, 2, 2], vec![0; 8], phantom.labels.affine).unwrap();
            let err = part_dice(&mesh, &elsewhere, &phantom.labels).unwrap_err();
            assert!(err.to_string().contains("one grid"), "{err}");
            for (k, &(label, name)) in organ.parts().iter().enumerate() {
                let part = mesh.classes.id_of(name).unwrap();
                assert_eq!(
                    label as usize,
                    k + 1,
                    "part_dice reads part k as label k + 1"
                );
                assert_eq!(reported[k].name, name);
                let filled =
                    voxelise_part(&mesh, part, phantom.labels.dims, phantom.labels.affine).unwrap();
                let truth: Vec<bool> = phantom.labels.data.iter().map(|&l| l == label).collect();
                let d = dice(&filled, &truth);
                println!("{} seed {seed} {name}: Dice {d:.4}", organ.name());
                assert_eq!(reported[k].mesh, Some(d), "{name}");
                assert_eq!(reported[k].segmentation, Some(1.0), "{name}");
                assert!(d >= 0.97, "{} seed {seed} {name}: Dice {d}", organ.name());
            }
            let g = gaps(&phantom.labels, |l| l == 0, Connectivity::Six).unwrap();
            assert_eq!(
                g.count,
                0,
                "{} seed {seed}: gaps {:?}",
                organ.name(),
                g.sizes
            );
        }
    }
}
