//! Voxel overlap: the Dice coefficient (Dice 1945, "Measures of the amount of ecologic
//! association between species"), Dice = 2|A∩B| / (|A| + |B|) per label, on one voxel grid.

use super::MetricsError;

/// Dice of one label.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiceScore {
    /// The label value.
    pub label: u16,
    /// In [0, 1]; `None` when the label is absent from both volumes (Dice is undefined).
    pub dice: Option<f64>,
    /// Voxels with the label in the prediction.
    pub predicted_voxels: usize,
    /// Voxels with the label in the ground truth.
    pub true_voxels: usize,
}

/// Dice of every label in `labels` between `predicted` and `truth` (same length: the same
/// grid), or an error naming the mismatch.
pub fn dice_per_label(
    predicted: &[u16],
    truth: &[u16],
    labels: &[u16],
) -> Result<Vec<DiceScore>, MetricsError> {
    if predicted.len() != truth.len() {
        return Err(MetricsError::GridMismatch {
            predicted: predicted.len(),
            truth: truth.len(),
        });
    }
    Ok(labels
        .iter()
        .map(|&label| {
            let (mut p, mut t, mut both) = (0usize, 0usize, 0usize);
            for (&a, &b) in predicted.iter().zip(truth) {
                let (ia, ib) = (a == label, b == label);
                p += ia as usize;
                t += ib as usize;
                both += (ia && ib) as usize;
            }
            DiceScore {
                label,
                dice: (p + t > 0).then(|| 2.0 * both as f64 / (p + t) as f64),
                predicted_voxels: p,
                true_voxels: t,
            }
        })
        .collect())
}

/// Dice of an inside-mask against the voxels of `truth` equal to `label` (same grid; a shorter
/// side counts as `false`); `None` when both are empty.
pub fn mask_dice(mask: &[bool], truth: &[u16], label: u16) -> Option<f64> {
    let (mut ours, mut theirs, mut both) = (0usize, 0usize, 0usize);
    for (&m, &t) in mask.iter().zip(truth) {
        let t = t == label;
        ours += m as usize;
        theirs += t as usize;
        both += (m && t) as usize;
    }
    (ours + theirs > 0).then(|| 2.0 * both as f64 / (ours + theirs) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dice_counts_overlap() {
        // label 1: predicted {0,1,2}, truth {1,2,3} → 2·2/(3+3); label 2 absent in truth.
        let p = [1, 1, 1, 0, 2];
        let t = [0, 1, 1, 1, 0];
        let d = dice_per_label(&p, &t, &[1, 2, 3]).unwrap();
        assert_eq!(d[0].dice, Some(4.0 / 6.0));
        assert_eq!(d[1].dice, Some(0.0));
        assert_eq!(d[2].dice, None);
        assert!(dice_per_label(&p, &t[..4], &[1]).is_err());
    }

    #[test]
    fn mask_dice_matches_label_dice() {
        let p = [1u16, 1, 1, 0, 2];
        let t = [0u16, 1, 1, 1, 0];
        let mask: Vec<bool> = p.iter().map(|&v| v == 1).collect();
        assert_eq!(mask_dice(&mask, &t, 1), Some(4.0 / 6.0));
        assert_eq!(mask_dice(&[false; 5], &t, 2), None);
        assert_eq!(mask_dice(&[true, false], &[0, 0], 1), Some(0.0));
    }
}
