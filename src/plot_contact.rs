//! Figures of the collision-handling pipeline ([`crate::contact`]): the residual per joint with
//! its two thresholds and the detection instants ([`residual_figure`], panels through
//! [`crate::plot::plot_panels`]), and the arm in two orthogonal views with the true and estimated
//! contact points and force arrows ([`arm_figure`]).
//!
//! The arm is drawn from its collision geometry: each link's surface samples
//! ([`crate::contact::surface::LinkSurface`]) placed at the pose `q` and projected on the view's
//! plane, outlined by their 2-D convex hull (Andrew's monotone chain), so that what is drawn is
//! what the localization searches over.

use std::path::Path;

use nalgebra::Vector3;
use plotters::prelude::*;

use crate::contact::surface::LinkSurface;
use crate::contact::ContactEstimate;
use crate::dynamics::{forward_kinematics, Workspace};
use crate::model::Model;
use crate::plot::{plot_panels, LineStyle, Panel, PlotError, Series};

/// The residual of one joint over time, with the levels it was tested against.
#[derive(Clone, Debug)]
pub struct JointResidual<'a> {
    /// Joint name.
    pub name: &'a str,
    /// `|τ̂_ext|` per sample (N m or N).
    pub residual: &'a [f64],
    /// Contact level per sample.
    pub contact: &'a [f64],
    /// Collision level per sample.
    pub collision: &'a [f64],
}

/// Writes the residual figure: one panel per joint, `|τ̂_ext|` solid, the contact and collision
/// levels dashed, each instant of `detections` (s) a dotted vertical line.
///
/// # Errors
/// As [`plot_panels`] (lengths of `t` and a joint's series differ, drawing or writing fails).
pub fn residual_figure(
    path: &Path,
    title: &str,
    t: &[f64],
    joints: &[JointResidual],
    detections: &[f64],
) -> Result<(), PlotError> {
    // vertical segments, one per detection, broken apart by NaN (plot_panels splits lines there)
    let marks: Vec<(Vec<f64>, Vec<f64>)> = joints
        .iter()
        .map(|j| {
            let top = j
                .residual
                .iter()
                .chain(j.collision)
                .copied()
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max);
            let mut x = Vec::with_capacity(3 * detections.len());
            let mut y = Vec::with_capacity(3 * detections.len());
            for &d in detections {
                x.extend([d, d, f64::NAN]);
                y.extend([0.0, top, f64::NAN]);
            }
            (x, y)
        })
        .collect();
    let panels: Vec<Panel> = joints
        .iter()
        .zip(&marks)
        .map(|(j, (mx, my))| {
            let mut series = vec![
                Series {
                    label: "|τ̂_ext|".into(),
                    x: t,
                    y: j.residual,
                    style: LineStyle::Solid,
                    color_index: 0,
                },
                Series {
                    label: "contact level".into(),
                    x: t,
                    y: j.contact,
                    style: LineStyle::Dashed,
                    color_index: 2,
                },
                Series {
                    label: "collision level".into(),
                    x: t,
                    y: j.collision,
                    style: LineStyle::Dashed,
                    color_index: 1,
                },
            ];
            if !detections.is_empty() {
                series.push(Series {
                    label: "detected".into(),
                    x: mx,
                    y: my,
                    style: LineStyle::Dotted,
                    color_index: 7,
                });
            }
            Panel {
                title: j.name.to_string(),
                y_label: "residual".into(),
                series,
            }
        })
        .collect();
    plot_panels(path, title, "time (s)", &panels)
}

/// A contact drawn on the arm: a point and the force on the robot there (world).
#[derive(Clone, Debug)]
pub struct DrawnContact {
    /// Point (m, world).
    pub point: [f64; 3],
    /// Force (N, world).
    pub force: [f64; 3],
    /// The simulator's truth (drawn hollow, black) or the estimate (filled, red).
    pub truth: bool,
}

/// Most contact episodes [`ContactEpisodes`] keeps (later ones are not drawn).
pub const MAX_EPISODES: usize = 64;

/// How long after an episode's onset its sample is taken (s): the observer has settled (the
/// force figures of README's collision section are from 100 ms after detection).
pub const EPISODE_SAMPLE_DELAY_S: f64 = 0.1;

/// The contacts of the arm figure, gathered tick by tick without allocating (buffers sized at
/// [`ContactEpisodes::new`]): an episode is a run of located samples on one link (a detection,
/// or a new link within one: pushes back to back stay detected); each is drawn at its sample
/// [`EPISODE_SAMPLE_DELAY_S`] after its onset (its last when shorter): the estimate, and the
/// truth at that same tick when the caller has it (`simulate`; `estimate` never sees it), or
/// else the episode's last true contact before it.
#[derive(Clone, Debug)]
pub struct ContactEpisodes {
    drawn: Vec<DrawnContact>,
    episodes: usize,
    /// The open episode: its body, onset, and whether its sample is final.
    open: Option<(usize, f64, bool)>,
    /// Estimate and truth of the open episode's sample.
    est: DrawnContact,
    truth: Option<DrawnContact>,
    /// Joint positions of the open episode's sample, and of the last closed one.
    open_q: Vec<f64>,
    pose: Vec<f64>,
    has_pose: bool,
}

impl ContactEpisodes {
    /// For a robot of `dof` joints.
    pub fn new(dof: usize) -> Self {
        let blank = DrawnContact {
            point: [0.0; 3],
            force: [0.0; 3],
            truth: false,
        };
        Self {
            drawn: Vec::with_capacity(2 * MAX_EPISODES),
            episodes: 0,
            open: None,
            est: blank.clone(),
            truth: None,
            open_q: vec![0.0; dof],
            pose: vec![0.0; dof],
            has_pose: false,
        }
    }

    /// One sample: time, the joint positions to draw the arm at, the pipeline's estimate, and
    /// the true contact (point, force on the robot; world) when known.
    pub fn add(
        &mut self,
        t: f64,
        q: &[f64],
        est: &ContactEstimate,
        truth: Option<([f64; 3], [f64; 3])>,
    ) {
        let located = est.collision > 0 && est.candidates > 0;
        let body = est.body.filter(|_| located);
        if self.open.map(|o| o.0) != body {
            self.close();
        }
        let Some(b) = body else {
            return;
        };
        let (start, fixed) = match self.open {
            Some((_, start, fixed)) => (start, fixed),
            None => {
                self.truth = None;
                (t, false)
            }
        };
        if !fixed {
            self.est.point = est.point;
            self.est.force = est.force;
            // the truth at the sample, or the last one of the episode before it (a reaction
            // can end the contact before the sample while the flag still holds)
            if let Some((point, force)) = truth {
                self.truth = Some(DrawnContact {
                    point,
                    force,
                    truth: true,
                });
            }
            self.open_q.copy_from_slice(q);
        }
        self.open = Some((b, start, fixed || t - start >= EPISODE_SAMPLE_DELAY_S));
    }

    /// Ends the open episode (at the end of the log or run).
    pub fn close(&mut self) {
        if self.open.take().is_none() {
            return;
        }
        if self.episodes < MAX_EPISODES {
            self.drawn.push(self.est.clone());
            if let Some(tr) = self.truth.take() {
                self.drawn.push(tr);
            }
            self.episodes += 1;
            self.pose.copy_from_slice(&self.open_q);
            self.has_pose = true;
        }
    }

    /// The closed episodes' contacts: each episode's estimate, then its truth when known.
    pub fn drawn(&self) -> &[DrawnContact] {
        &self.drawn
    }

    /// Joint positions at the last closed episode's sample.
    pub fn pose(&self) -> Option<&[f64]> {
        self.has_pose.then_some(self.pose.as_slice())
    }
}

/// Each link's surface samples in world coordinates at `q` (one entry per surface, with its
/// link name).
pub fn link_points(
    model: &Model,
    surfaces: &[LinkSurface],
    q: &[f64],
) -> Vec<(String, Vec<[f64; 3]>)> {
    let mut ws = Workspace::new(model);
    forward_kinematics(model, &mut ws, q);
    surfaces
        .iter()
        .map(|s| {
            let x = ws.world_from_body(s.body);
            let pts = s
                .samples
                .iter()
                .map(|p| {
                    let w: Vector3<f64> = x.rot * p.point + x.trans;
                    [w.x, w.y, w.z]
                })
                .collect();
            (s.link.clone(), pts)
        })
        .collect()
}

/// Convex hull of 2-D points (Andrew's monotone chain), counter-clockwise, no repeated end.
fn hull(mut p: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    p.retain(|a| a.0.is_finite() && a.1.is_finite());
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut h: Vec<(f64, f64)> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = h.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

/// Writes the arm figure: two orthogonal views (world x–z and y–z), each link the outline of
/// its collision surface, the contacts as points with force arrows (the longest arrow 25 % of
/// the drawing's extent).
///
/// # Errors
/// [`PlotError::Draw`] if plotters fails, [`PlotError::Io`] if the file cannot be written.
pub fn arm_figure(
    path: &Path,
    title: &str,
    links: &[(String, Vec<[f64; 3]>)],
    contacts: &[DrawnContact],
) -> Result<(), PlotError> {
    let mut svg = String::new();
    draw_arm(&mut svg, title, links, contacts).map_err(|reason| PlotError::Draw {
        path: path.to_path_buf(),
        reason,
    })?;
    std::fs::write(path, svg).map_err(|source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn draw_arm(
    svg: &mut String,
    title: &str,
    links: &[(String, Vec<[f64; 3]>)],
    contacts: &[DrawnContact],
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<_>| e.to_string();
    // one scale for both views and both axes, so that shapes are not distorted
    let all = links
        .iter()
        .flat_map(|l| l.1.iter())
        .chain(contacts.iter().map(|c| &c.point));
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in all {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if !lo[0].is_finite() {
        (lo, hi) = ([-1.0; 3], [1.0; 3]);
    }
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.1, f64::max);
    let fmax = contacts
        .iter()
        .map(|c| Vector3::from(c.force).norm())
        .fold(0.0, f64::max);
    let arrow = if fmax > 0.0 {
        0.25 * extent / fmax
    } else {
        0.0
    };
    let half = 0.5 * extent + 0.3 * extent;
    let root = SVGBackend::with_string(svg, (1200, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let body = root.titled(title, ("sans-serif", 22)).map_err(err)?;
    let views = [(0usize, "world x (m)"), (1usize, "world y (m)")];
    for ((h_axis, h_label), area) in views.iter().zip(body.split_evenly((1, 2))) {
        let ch = 0.5 * (lo[*h_axis] + hi[*h_axis]);
        let cz = 0.5 * (lo[2] + hi[2]);
        let mut chart = ChartBuilder::on(&area)
            .caption(
                format!("view along world {}", if *h_axis == 0 { "y" } else { "x" }),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((ch - half)..(ch + half), (cz - half)..(cz + half))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(*h_label)
            .y_desc("world z (m)")
            .label_style(("sans-serif", 12))
            .max_light_lines(1)
            .draw()
            .map_err(err)?;
        for (i, (_, pts)) in links.iter().enumerate() {
            let outline = hull(pts.iter().map(|p| (p[*h_axis], p[2])).collect());
            if outline.len() < 3 {
                continue;
            }
            let shade = if i % 2 == 0 { 205 } else { 180 };
            chart
                .draw_series(std::iter::once(Polygon::new(
                    outline.clone(),
                    RGBColor(shade, shade, shade + 20).filled(),
                )))
                .map_err(err)?;
            let mut closed = outline;
            closed.push(closed[0]);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    closed,
                    RGBColor(90, 90, 110).stroke_width(1),
                )))
                .map_err(err)?;
        }
        for (kind, truth) in [("true", true), ("estimated", false)] {
            let color = if truth { BLACK } else { RGBColor(214, 39, 40) };
            let mut first = true;
            for c in contacts.iter().filter(|c| c.truth == truth) {
                let p = (c.point[*h_axis], c.point[2]);
                let tip = (p.0 + arrow * c.force[*h_axis], p.1 + arrow * c.force[2]);
                // the force acts on the robot: the arrow ends at the point, like a push
                let tail = (2.0 * p.0 - tip.0, 2.0 * p.1 - tip.1);
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![tail, p],
                        color.stroke_width(2),
                    )))
                    .map_err(err)?;
                let style = if truth {
                    color.stroke_width(2)
                } else {
                    color.filled()
                };
                let anno = chart
                    .draw_series(std::iter::once(Circle::new(p, 5, style)))
                    .map_err(err)?;
                if first {
                    first = false;
                    anno.label(format!("{kind} point, force → point"))
                        .legend(move |(x, y)| Circle::new((x + 10, y), 5, style));
                }
            }
        }
        if !contacts.is_empty() {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(err)?;
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_a_square_with_inner_points_is_its_corners() {
        let mut p = vec![(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)];
        p.extend([(0.5, 0.5), (0.2, 0.7), (0.5, 0.0)]);
        let h = hull(p);
        assert_eq!(h.len(), 4, "{h:?}");
        for c in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)] {
            assert!(h.contains(&c), "{c:?} missing from {h:?}");
        }
        // counter-clockwise: positive signed area
        let area: f64 = (0..h.len())
            .map(|i| {
                let (a, b) = (h[i], h[(i + 1) % h.len()]);
                a.0 * b.1 - b.0 * a.1
            })
            .sum();
        assert!((area * 0.5 - 1.0).abs() < 1e-12);
    }
}
