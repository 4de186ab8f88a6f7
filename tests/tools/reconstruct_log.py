"""What `printmesh reconstruct` printed, read back for the results tables (results/real/*.sh)."""
import re


def organ_mask(log):
    """`--organ-mask`'s figures: (union Dice, "% inside" text, mesh mL), dashes when absent."""
    m = re.search(r"organ mask: union of the parts Dice ([0-9.]+), ([0-9.]+) % of the mesh "
                  r"inside the organ \(mesh ([0-9.]+) mL, mask ([0-9.]+) mL\)", log)
    return (m.group(1), m.group(2) + " %", m.group(3)) if m else ("–",) * 3


def validity(log):
    """The validity verdict with the checks that failed, e.g. "FAIL (self-intersecting face
    pairs 62)"; a dash when the log has none."""
    v = re.search(r"valid: (\w+)", log)
    failing = [re.sub(r"\s+", " ", f.strip()) for f in
               re.findall(r"^\s*(.*?):? FAIL$", log, re.M) if not f.strip().startswith("valid")]
    return (v.group(1) + (f" ({'; '.join(failing)})" if failing else "")) if v else "–"
