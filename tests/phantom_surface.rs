//! Ground truth from phantoms, end to end: the multi-label surface of every organ's phantom
//! has every template class, walls shared exactly, no self-intersections, and each part's
//! closed surface voxelises back onto its label with Dice ≥ 0.97; phantoms have no gaps.

use printmesh::phantom::{OrganPhantom, PhantomOptions, generate};
use printmesh::surface::{Connectivity, LabelSpec, dice, extract, gaps, voxelise_part};
use printmesh::template::{Organ, Template};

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
            for &(label, name) in organ.parts() {
                let part = mesh.classes.id_of(name).unwrap();
                let filled =
                    voxelise_part(&mesh, part, phantom.labels.dims, phantom.labels.affine).unwrap();
                let truth: Vec<bool> = phantom.labels.data.iter().map(|&l| l == label).collect();
                let d = dice(&filled, &truth);
                println!("{} seed {seed} {name}: Dice {d:.4}", organ.name());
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
