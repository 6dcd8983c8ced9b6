//! A learned network's graph drawn beside the true one, `learned.svg` and `learned.png` of
//! `bel learn --structure`: the truth on the left, the learned graph on the right, each node in
//! the same place in both. In the learned panel an arc of both graphs is black, a learned arc
//! that the truth has the other way round orange, one the truth lacks red, and a true arc not
//! learned either way dashed grey; a variable the truth lacks (a hidden variable found) is a
//! hollow node. A DBN is drawn as its two slices unrolled.
//!
//! The layout is written here (no graph-layout crate is among bel's dependencies, and the
//! pictures need little): rows by depth in the true graph (the longest path from a root), a
//! hidden variable one row above its highest child, and each row ordered by the mean place of
//! its nodes' parents in the rows above, which keeps most arcs short and uncrossed.

use std::path::Path;

use bel::pgm::BayesNet;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::plot::svg_to_png;
use super::{CliError, CliResult, io_error};

const PANEL_W: u32 = 900;
const ROW_H: u32 = 80;
/// Tallest picture: a deeper graph gets thinner rows (at least [`MIN_ROW_H`]) so that its PNG
/// stays a bitmap of reasonable size.
const MAX_H: u32 = 6000;
const MIN_ROW_H: u32 = 24;
const TOP: u32 = 60;
const BOTTOM: u32 = 70;
const RADIUS: i32 = 6;
/// Longest label drawn in full; longer names are cut ([`label`]), so dense rows stay legible.
const LABEL_CHARS: usize = 14;

const SAME: RGBColor = RGBColor(30, 30, 30);
const REVERSED: RGBColor = RGBColor(230, 130, 0);
const EXTRA: RGBColor = RGBColor(214, 39, 40);
const MISSED: RGBColor = RGBColor(150, 150, 150);
const NODE: RGBColor = RGBColor(31, 119, 180);

/// The two graphs over one set of nodes: the truth's variables, then the learned network's
/// variables the truth lacks.
struct Graphs {
    names: Vec<String>,
    hidden: Vec<bool>,
    truth: Vec<(usize, usize)>,
    learned: Vec<(usize, usize)>,
}

impl Graphs {
    fn of(learned: &BayesNet, truth: &BayesNet) -> Graphs {
        let mut names: Vec<String> = truth.variables.iter().map(|v| v.name.clone()).collect();
        let mut hidden = vec![false; names.len()];
        for v in &learned.variables {
            if truth.variable_index(&v.name).is_none() {
                names.push(v.name.clone());
                hidden.push(true);
            }
        }
        let node = |n: &BayesNet, v: usize| names.iter().position(|m| *m == n.variables[v].name).expect("every node");
        let arcs = |n: &BayesNet| -> Vec<(usize, usize)> {
            n.cpts.iter().flat_map(|c| c.parents.iter().map(move |&p| (node(n, p), node(n, c.child)))).collect()
        };
        let (truth, learned) = (arcs(truth), arcs(learned));
        Graphs { names, hidden, truth, learned }
    }

    /// Each node's row: its depth in the true graph; a hidden node one above its highest
    /// child (every row moved down one when that would be above the first).
    fn rows(&self) -> Vec<usize> {
        let n = self.names.len();
        let mut depth: Vec<i64> = vec![0; n];
        // Longest paths by relaxation: the true graph is acyclic, so n rounds suffice.
        for _ in 0..n {
            let mut changed = false;
            for &(p, c) in &self.truth {
                if depth[c] < depth[p] + 1 {
                    depth[c] = depth[p] + 1;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        for h in (0..n).filter(|&v| self.hidden[v]) {
            let highest = self.learned.iter().filter(|&&(p, _)| p == h).map(|&(_, c)| depth[c]).min();
            depth[h] = highest.map_or(0, |d| d - 1);
        }
        let top = depth.iter().copied().min().unwrap_or(0);
        depth.iter().map(|&d| (d - top) as usize).collect()
    }

    /// Each node's place: x in (0, 1) within its row, its row, and its position in the row.
    fn layout(&self) -> Vec<(f64, usize, usize)> {
        let rows = self.rows();
        let count = rows.iter().copied().max().map_or(0, |r| r + 1);
        let (mut x, mut at) = (vec![0.5; self.names.len()], vec![0; self.names.len()]);
        for r in 0..count {
            let mut members: Vec<usize> = (0..self.names.len()).filter(|&v| rows[v] == r).collect();
            // The mean place of the parents already placed (true arcs, then learned ones for
            // a hidden node's children), else the node's own order.
            let key = |v: usize| {
                let above: Vec<f64> = self
                    .truth
                    .iter()
                    .chain(&self.learned)
                    .filter(|&&(p, c)| c == v && rows[p] < r)
                    .map(|&(p, _)| x[p])
                    .collect();
                if above.is_empty() {
                    v as f64 / self.names.len() as f64
                } else {
                    above.iter().sum::<f64>() / above.len() as f64
                }
            };
            let keys: Vec<f64> = members.iter().map(|&v| key(v)).collect();
            let mut order: Vec<usize> = (0..members.len()).collect();
            order.sort_by(|&a, &b| keys[a].total_cmp(&keys[b]).then(members[a].cmp(&members[b])));
            members = order.into_iter().map(|i| members[i]).collect();
            for (i, &v) in members.iter().enumerate() {
                x[v] = (i as f64 + 0.5) / members.len() as f64;
                at[v] = i;
            }
        }
        (0..self.names.len()).map(|v| (x[v], rows[v], at[v])).collect()
    }
}

/// How an arc of the learned panel is drawn.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Same,
    Reversed,
    Extra,
    Missed,
}

impl Kind {
    fn color(self) -> RGBColor {
        match self {
            Kind::Same => SAME,
            Kind::Reversed => REVERSED,
            Kind::Extra => EXTRA,
            Kind::Missed => MISSED,
        }
    }
}

fn draw_error(e: impl std::fmt::Display) -> CliError {
    CliError::Failed(format!("drawing the learned graph: {e}"))
}

type Area<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// An arc from `a` to `b` (pixel centres), stopped at the nodes' rims, with its head.
fn arrow(area: &Area, a: (i32, i32), b: (i32, i32), kind: Kind) -> CliResult<()> {
    let (dx, dy) = ((b.0 - a.0) as f64, (b.1 - a.1) as f64);
    let len = dx.hypot(dy);
    if len < 2.0 * RADIUS as f64 + 1.0 {
        return Ok(());
    }
    let (ux, uy) = (dx / len, dy / len);
    let at = |p: (i32, i32), d: f64| ((p.0 as f64 + ux * d) as i32, (p.1 as f64 + uy * d) as i32);
    let (from, to) = (at(a, RADIUS as f64), at(b, -(RADIUS as f64) - 1.0));
    let color = kind.color();
    if kind == Kind::Missed {
        area.draw(&DashedPathElement::new(vec![from, to], 5, 4, color.stroke_width(1))).map_err(draw_error)?;
        return Ok(());
    }
    area.draw(&PathElement::new(vec![from, to], color.stroke_width(if kind == Kind::Same { 1 } else { 2 })))
        .map_err(draw_error)?;
    // The head: a triangle 9 px long, 7 px wide, its tip on the rim.
    let (bx, by) = (to.0 as f64 - ux * 9.0, to.1 as f64 - uy * 9.0);
    let side = |s: f64| ((bx - uy * 3.5 * s) as i32, (by + ux * 3.5 * s) as i32);
    area.draw(&Polygon::new(vec![to, side(1.0), side(-1.0)], color.filled())).map_err(draw_error)
}

/// `name` cut to [`LABEL_CHARS`] in the middle, keeping its end (a DBN's slice suffix).
fn label(name: &str) -> String {
    let chars: Vec<char> = name.chars().collect();
    if chars.len() <= LABEL_CHARS {
        return name.to_string();
    }
    let (head, tail) = (LABEL_CHARS - 4, 3);
    chars[..head].iter().chain(&['\u{2026}']).chain(&chars[chars.len() - tail..]).collect()
}

/// A node's centre in pixels, and whether its label goes above it (alternating along a row,
/// so that neighbours' names do not meet).
type Place = ((i32, i32), bool);

fn panel(area: &Area, g: &Graphs, places: &[Place], arcs: &[((usize, usize), Kind)], title: &str) -> CliResult<()> {
    area.draw(&Text::new(title.to_string(), (16, 14), ("sans-serif", 20).into_font().color(&BLACK)))
        .map_err(draw_error)?;
    for &((p, c), kind) in arcs {
        arrow(area, places[p].0, places[c].0, kind)?;
    }
    let font = ("sans-serif", 11).into_font().color(&BLACK);
    for (v, &((x, y), above)) in places.iter().enumerate() {
        let style = if g.hidden[v] { NODE.stroke_width(2) } else { NODE.filled() };
        area.draw(&Circle::new((x, y), RADIUS, style)).map_err(draw_error)?;
        let name = label(&g.names[v]);
        let width = 6 * name.chars().count() as i32;
        let at = (x - width / 2, if above { y - RADIUS - 15 } else { y + RADIUS + 3 });
        area.draw(&Text::new(name, at, font.clone())).map_err(draw_error)?;
    }
    Ok(())
}

/// The SVG text of the picture and its size in pixels.
fn render(learned: &BayesNet, truth: &BayesNet) -> CliResult<(String, (u32, u32))> {
    let g = Graphs::of(learned, truth);
    let layout = g.layout();
    let rows = layout.iter().map(|&(_, r, _)| r + 1).max().unwrap_or(1) as u32;
    let row_h = ((MAX_H - TOP - BOTTOM) / rows).clamp(MIN_ROW_H, ROW_H);
    let size = (2 * PANEL_W, TOP + rows * row_h + BOTTOM);
    let places: Vec<Place> = layout
        .iter()
        .map(|&(x, r, i)| {
            (((30.0 + x * (PANEL_W - 60) as f64) as i32, (TOP + r as u32 * row_h + row_h / 2) as i32), i % 2 == 0)
        })
        .collect();
    let has = |arcs: &[(usize, usize)], a: (usize, usize)| arcs.contains(&a);
    let mut compared: Vec<((usize, usize), Kind)> = g
        .learned
        .iter()
        .map(|&(p, c)| {
            let kind = if has(&g.truth, (p, c)) {
                Kind::Same
            } else if has(&g.truth, (c, p)) {
                Kind::Reversed
            } else {
                Kind::Extra
            };
            ((p, c), kind)
        })
        .collect();
    compared.extend(
        g.truth
            .iter()
            .filter(|&&(p, c)| !has(&g.learned, (p, c)) && !has(&g.learned, (c, p)))
            .map(|&a| (a, Kind::Missed)),
    );
    // Missed arcs first, so the learned ones are drawn over them.
    compared.sort_by_key(|&(_, k)| k != Kind::Missed);
    let count = |k: Kind| compared.iter().filter(|&&(_, kind)| kind == k).count();
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let (left, right) = root.split_horizontally(PANEL_W);
        let truth_arcs: Vec<((usize, usize), Kind)> = g.truth.iter().map(|&a| (a, Kind::Same)).collect();
        panel(&left, &g, &places, &truth_arcs, &format!("true graph, {} arcs", g.truth.len()))?;
        panel(&right, &g, &places, &compared, &format!("learned graph, {} arcs", g.learned.len()))?;
        let legend = [
            (Kind::Same, format!("in both ({})", count(Kind::Same))),
            (Kind::Reversed, format!("reversed ({})", count(Kind::Reversed))),
            (Kind::Extra, format!("not in the truth ({})", count(Kind::Extra))),
            (Kind::Missed, format!("missed ({})", count(Kind::Missed))),
        ];
        let y = (size.1 - BOTTOM / 2) as i32;
        let font = ("sans-serif", 14).into_font().color(&BLACK);
        for (i, (kind, label)) in legend.into_iter().enumerate() {
            let x = 20 + 210 * i as i32;
            arrow(&right, (x, y), (x + 40, y), kind)?;
            right.draw(&Text::new(label, (x + 48, y - 8), font.clone())).map_err(draw_error)?;
        }
    }
    Ok((text, size))
}

/// Writes the picture as `svg` and `png`.
pub fn write_compared_graph(svg: &Path, png: &Path, learned: &BayesNet, truth: &BayesNet) -> CliResult<()> {
    let (text, (w, h)) = render(learned, truth)?;
    std::fs::write(svg, &text).map_err(io_error(svg))?;
    std::fs::write(png, svg_to_png(&text, w, h)?).map_err(io_error(png))
}

#[cfg(test)]
mod tests {
    use super::*;
    use bel::pgm::model::network::{Cpt, Variable};

    fn net(name: &str, vars: &[&str], arcs: &[(usize, usize)]) -> BayesNet {
        let variables: Vec<Variable> =
            vars.iter().map(|n| Variable { name: n.to_string(), states: vec!["a".into(), "b".into()] }).collect();
        let cpts = (0..vars.len())
            .map(|c| {
                let parents: Vec<usize> = arcs.iter().filter(|a| a.1 == c).map(|a| a.0).collect();
                Cpt { child: c, table: vec![0.5; 2 << parents.len()], parents }
            })
            .collect();
        BayesNet { name: name.into(), variables, cpts }
    }

    /// Rows follow the true graph's depth, a hidden node sits above its highest child, and
    /// the arcs are classed as the DOT file classes them.
    #[test]
    fn rows_follow_the_truth_and_a_hidden_node_sits_above_its_children() {
        let truth = net("t", &["A", "B", "C", "D"], &[(0, 1), (1, 2), (0, 3)]);
        let learned = net("l", &["A", "B", "C", "D", "H"], &[(1, 0), (1, 2), (4, 0), (4, 3), (3, 2)]);
        let g = Graphs::of(&learned, &truth);
        assert_eq!(g.hidden, [false, false, false, false, true]);
        // A at 0, B and D at 1, C at 2; H above A, so every row moves down one.
        assert_eq!(g.rows(), [1, 2, 3, 2, 0]);
        let layout = g.layout();
        assert!(layout.iter().all(|&(x, _, _)| x > 0.0 && x < 1.0));
        let (svg, (w, h)) = render(&learned, &truth).unwrap();
        assert_eq!((w, h), (2 * PANEL_W, TOP + 4 * ROW_H + BOTTOM));
        for label in ["in both (1)", "reversed (1)", "not in the truth (3)", "missed (1)"] {
            assert!(svg.contains(label), "{label} missing");
        }
        assert_eq!(label("FYdotDiffSens_0"), "FYdotDiffS\u{2026}s_0");
        assert_eq!(label("LatAct_1"), "LatAct_1");
    }
}
