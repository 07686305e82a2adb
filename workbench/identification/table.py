"""The table ``workbench identify`` prints, and the report page shows, from the identify
summary alone: each base parameter, its reference (the truth, or a URDF's prior) and each
method's estimate with its relative std."""

from __future__ import annotations


def identification_rows(ident: dict) -> list[tuple[str, ...]]:
    """The table's rows, the header first: base parameter, reference, ``estimate (rel std %)``
    per method."""
    methods = list(ident["methods"])
    reference, values = ("true", ident["true_base"]) if "true_base" in ident else ("prior (URDF)", ident["prior_base"])
    rows = [("base parameter", reference, *(f"{m} (rel std %)" for m in methods))]
    for i, name in enumerate(ident["base_parameters"]):
        cells = [
            f"{ident['methods'][m]['beta'][i]:.6g} ({ident['methods'][m]['rel_std_percent'][i]:.2g})" for m in methods
        ]
        rows.append((name, f"{values[i]:.6g}", *cells))
    return rows


def identification_notes(ident: dict) -> list[str]:
    """The lines under the table: rank and condition number, the std's method, a log's
    validation R^2 and broken constraints."""
    lines = [f"rank {ident['rank']}, condition number {ident['cond']:.4g}"]
    if "std_method" in ident:
        lines.append(f"std: {ident['std_method']}")
    if ident.get("source") == "log":
        for m, e in ident["methods"].items():
            r2 = ", ".join(f"{v:.3f}" for v in e["validation"]["r2"])
            broken = "; ".join(e["violations"]) or "none"
            lines.append(f"{m}: validation R^2 per joint {r2}; physical constraints broken: {broken}")
        r2 = ", ".join(f"{v:.3f}" for v in ident["prior"]["validation"]["r2"])
        lines.append(f"urdf prior: validation R^2 per joint {r2}")
    return lines


def identification_table(ident: dict) -> str:
    """The terminal table of ``workbench identify`` from the summary the stage wrote."""
    rows = identification_rows(ident)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines + identification_notes(ident))
