//! Static polygonal obstacles for ORCA: RVO2-style preprocessing (counter-clockwise vertex chains
//! with convexity flags, unit edge directions and next/prev links), RVO2's obstacle k-d tree, and
//! the obstacle half-planes an agent must respect.
//!
//! The tree is kept even though a crowd scene has few edges, because it is part of RVO2's
//! semantics: building it splits every edge that crosses a splitting line (the split point becomes
//! a convex vertex), and its traversal order decides which of two equally near edges comes first.
//! Both change which obstacle lines an agent gets, so matching RVO2 means building the same tree.
//! Deliberately not here: agents, and any notion of an obstacle's inside beyond vertex order.

use super::lp::{EPSILON, Line, unit_or};
use super::{OrcaAgent, OrcaParams, tangent_left, tangent_right};
use crate::geometry::{Vec2, det, is_finite};

/// Why a set of polygons cannot be used as obstacles.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ObstacleError {
    #[error("obstacle polygon {polygon} has {count} vertices; at least 2 are needed")]
    TooFewVertices { polygon: usize, count: usize },
    #[error("obstacle polygon {polygon}: vertex {vertex} has a non-finite coordinate")]
    NonFinite { polygon: usize, vertex: usize },
    #[error("obstacle polygon {polygon}: vertex {vertex} repeats the vertex before it (zero-length edge)")]
    ZeroLengthEdge { polygon: usize, vertex: usize },
}

/// One obstacle vertex and the edge that leaves it toward `next`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleVertex {
    pub point: Vec2,
    /// Unit direction of the edge from this vertex to `next`.
    pub unit_dir: Vec2,
    /// True where the polygon's interior angle is at most 180 degrees (always for a segment).
    pub is_convex: bool,
    /// Index of the next vertex of the same polygon (counter-clockwise).
    pub next: usize,
    /// Index of the previous vertex of the same polygon.
    pub prev: usize,
    /// Index of the polygon, in the order given to [`Obstacles::new`].
    pub polygon: usize,
}

/// Preprocessed obstacles: every polygon's vertices, counter-clockwise, in one flat list, and the
/// k-d tree over their edges.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Obstacles {
    vertices: Vec<ObstacleVertex>,
    tree: Vec<TreeNode>,
    root: Option<usize>,
}

/// A tree node splits the plane along the edge leaving `vertex`: `left` holds the edges on its
/// left (inner) side, `right` those on its right.
#[derive(Clone, Copy, Debug, PartialEq)]
struct TreeNode {
    vertex: usize,
    left: Option<usize>,
    right: Option<usize>,
}

/// Positive when `c` lies left of the directed line `a -> b`.
#[inline]
fn left_of(a: Vec2, b: Vec2, c: Vec2) -> f64 {
    det(a - c, b - a)
}

impl Obstacles {
    /// No obstacles at all.
    pub fn none() -> Self {
        Self::default()
    }

    /// Preprocesses polygons the way RVO2's `addObstacle` does. A polygon with 2 vertices is a line
    /// segment (an obstacle from both sides); a clockwise polygon is reversed to counter-clockwise.
    pub fn new(polygons: &[Vec<Vec2>]) -> Result<Self, ObstacleError> {
        let mut vertices = Vec::with_capacity(polygons.iter().map(Vec::len).sum());
        for (polygon, points) in polygons.iter().enumerate() {
            Self::check(polygon, points)?;
            let n = points.len();
            let reversed = n > 2 && signed_area(points) < 0.0;
            let at = |k: usize| if reversed { points[n - 1 - k] } else { points[k] };
            let first = vertices.len();
            for k in 0..n {
                let next_k = (k + 1) % n;
                let prev_k = (k + n - 1) % n;
                let point = at(k);
                let is_convex = n == 2 || left_of(at(prev_k), point, at(next_k)) >= 0.0;
                vertices.push(ObstacleVertex {
                    point,
                    unit_dir: (at(next_k) - point).normalize(),
                    is_convex,
                    next: first + next_k,
                    prev: first + prev_k,
                    polygon,
                });
            }
        }
        let mut obstacles = Self { vertices, tree: Vec::new(), root: None };
        let all: Vec<usize> = (0..obstacles.vertices.len()).collect();
        obstacles.root = obstacles.build(&all);
        Ok(obstacles)
    }

    /// Builds the subtree over the edges leaving `edges`, as RVO2 does: the splitting edge is the
    /// one that minimises the larger side (then the smaller), earliest first; edges crossing its
    /// line are split in two.
    fn build(&mut self, edges: &[usize]) -> Option<usize> {
        if edges.is_empty() {
            return None;
        }
        let n = edges.len();
        let balance = |l: usize, r: usize| (l.max(r), l.min(r));
        let (mut best, mut best_l, mut best_r) = (0, n, n);
        for (i, &ei) in edges.iter().enumerate() {
            let (mut l, mut r) = (0, 0);
            for (j, &ej) in edges.iter().enumerate() {
                if i == j {
                    continue;
                }
                match self.side_of(ei, ej) {
                    Side::Left => l += 1,
                    Side::Right => r += 1,
                    Side::Both(..) => (l, r) = (l + 1, r + 1),
                }
                // The balance only grows, so stop as soon as this edge cannot win.
                if balance(l, r) >= balance(best_l, best_r) {
                    break;
                }
            }
            if balance(l, r) < balance(best_l, best_r) {
                (best, best_l, best_r) = (i, l, r);
            }
        }

        let split = edges[best];
        let mut left = Vec::with_capacity(best_l);
        let mut right = Vec::with_capacity(best_r);
        for (j, &ej) in edges.iter().enumerate() {
            if j == best {
                continue;
            }
            match self.side_of(split, ej) {
                Side::Left => left.push(ej),
                Side::Right => right.push(ej),
                Side::Both(start_left) => {
                    let new = self.split_edge(split, ej);
                    if start_left {
                        left.push(ej);
                        right.push(new);
                    } else {
                        right.push(ej);
                        left.push(new);
                    }
                }
            }
        }
        let node = self.tree.len();
        self.tree.push(TreeNode { vertex: split, left: None, right: None });
        let left = self.build(&left);
        let right = self.build(&right);
        self.tree[node].left = left;
        self.tree[node].right = right;
        Some(node)
    }

    /// Where edge `j` lies relative to the line through edge `i`.
    fn side_of(&self, i: usize, j: usize) -> Side {
        let (a, b) = (self.vertices[i].point, self.vertices[self.vertices[i].next].point);
        let j1 = left_of(a, b, self.vertices[j].point);
        let j2 = left_of(a, b, self.vertices[self.vertices[j].next].point);
        if j1 >= -EPSILON && j2 >= -EPSILON {
            Side::Left
        } else if j1 <= EPSILON && j2 <= EPSILON {
            Side::Right
        } else {
            Side::Both(j1 > 0.0)
        }
    }

    /// Cuts edge `j` where it crosses the line through edge `i`; returns the new vertex, which
    /// RVO2 marks convex and gives the direction of the edge it came from.
    fn split_edge(&mut self, i: usize, j: usize) -> usize {
        let (a, b) = (self.vertices[i].point, self.vertices[self.vertices[i].next].point);
        let j1 = self.vertices[j];
        let j2 = self.vertices[j1.next].point;
        let t = det(b - a, j1.point - a) / det(b - a, j1.point - j2);
        let new = self.vertices.len();
        self.vertices.push(ObstacleVertex {
            point: j1.point + (j2 - j1.point) * t,
            unit_dir: j1.unit_dir,
            is_convex: true,
            next: j1.next,
            prev: j,
            polygon: j1.polygon,
        });
        self.vertices[j1.next].prev = new;
        self.vertices[j].next = new;
        new
    }

    fn check(polygon: usize, points: &[Vec2]) -> Result<(), ObstacleError> {
        if points.len() < 2 {
            return Err(ObstacleError::TooFewVertices { polygon, count: points.len() });
        }
        if let Some(vertex) = points.iter().position(|p| !is_finite(*p)) {
            return Err(ObstacleError::NonFinite { polygon, vertex });
        }
        let n = points.len();
        if let Some(vertex) = (0..n).find(|&k| points[k] == points[(k + n - 1) % n]) {
            return Err(ObstacleError::ZeroLengthEdge { polygon, vertex });
        }
        Ok(())
    }

    /// Every vertex, polygon after polygon.
    pub fn vertices(&self) -> &[ObstacleVertex] {
        &self.vertices
    }

    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }

    /// Appends the obstacle ORCA lines for `me` to `lines`, nearest edge first, as RVO2 does.
    ///
    /// Only edges that face `me` and come within `time_horizon_obst * max_speed + radius` count.
    /// `near` is scratch space for the selected edges.
    pub(crate) fn push_lines(
        &self,
        me: &OrcaAgent,
        params: &OrcaParams,
        near: &mut Vec<(f64, usize)>,
        lines: &mut Vec<Line>,
    ) {
        if self.vertices.is_empty() {
            return;
        }
        let range = params.time_horizon_obst * me.max_speed + me.radius;
        self.select_near(me.position, range * range, near);
        let inv_horizon = 1.0 / params.time_horizon_obst;
        for &(_, i) in near.iter() {
            if let Some(line) = self.edge_line(i, me, inv_horizon, lines) {
                lines.push(line);
            }
        }
    }

    /// Edges facing `position` (it lies on their outer, right-hand side) within `range_sq`,
    /// sorted by distance; equal distances keep RVO2's tree traversal order.
    fn select_near(&self, position: Vec2, range_sq: f64, near: &mut Vec<(f64, usize)>) {
        near.clear();
        self.query(self.root, position, range_sq, near);
    }

    fn query(&self, node: Option<usize>, position: Vec2, range_sq: f64, near: &mut Vec<(f64, usize)>) {
        let Some(node) = node else { return };
        let TreeNode { vertex, left, right } = self.tree[node];
        let a = self.vertices[vertex].point;
        let b = self.vertices[self.vertices[vertex].next].point;
        let side = left_of(a, b, position);
        let (near_side, far_side) = if side >= 0.0 { (left, right) } else { (right, left) };
        self.query(near_side, position, range_sq, near);
        // Nothing beyond this edge's line can be in range when the line itself is not.
        if side * side / (b - a).norm_squared() < range_sq {
            if side < 0.0 {
                let dist_sq = dist_sq_to_segment(a, b, position);
                if dist_sq < range_sq {
                    near.push((dist_sq, vertex));
                    let mut k = near.len() - 1;
                    while k > 0 && dist_sq < near[k - 1].0 {
                        near.swap(k, k - 1);
                        k -= 1;
                    }
                }
            }
            self.query(far_side, position, range_sq, near);
        }
    }

    /// The half-plane that keeps `me` clear of edge `i` for the obstacle time horizon, or `None`
    /// when the edge adds nothing (already covered, seen past a non-convex vertex, or only
    /// constrained through a neighbouring edge's leg). RVO2's steps, in its order: the covered
    /// test, the collision cases, the legs, the foreign legs, the projection of the velocity.
    fn edge_line(&self, i: usize, me: &OrcaAgent, inv_horizon: f64, lines: &[Line]) -> Option<Line> {
        let edge = EdgeView::new(self, i, me);
        // Both ends of the edge already lie beyond an earlier line's cut-off: nothing new.
        if edge.covered(lines, inv_horizon) {
            return None;
        }
        if let Some(line) = edge.touching() {
            return line;
        }
        let mut legs = edge.legs()?;
        self.mark_foreign_legs(&mut legs);
        legs.project(me, inv_horizon)
    }

    /// A leg that would point into the neighbouring edge is replaced by that edge's direction;
    /// such a "foreign" leg is left to the neighbouring edge's own line.
    fn mark_foreign_legs(&self, legs: &mut Legs) {
        let left_neighbor = &self.vertices[legs.o1.prev];
        if legs.o1.is_convex && det(legs.left, -left_neighbor.unit_dir) >= 0.0 {
            legs.left = -left_neighbor.unit_dir;
            legs.left_foreign = true;
        }
        if legs.o2.is_convex && det(legs.right, legs.o2.unit_dir) <= 0.0 {
            legs.right = legs.o2.unit_dir;
            legs.right_foreign = true;
        }
    }
}

/// One obstacle edge (from vertex `i1` to `i2`) as an agent sees it: the two ends relative to the
/// agent, their squared distances, and where the agent's position projects onto the edge's line.
struct EdgeView<'a> {
    i1: usize,
    i2: usize,
    o1: &'a ObstacleVertex,
    o2: &'a ObstacleVertex,
    rel1: Vec2,
    rel2: Vec2,
    radius: f64,
    radius_sq: f64,
    dist_sq1: f64,
    dist_sq2: f64,
    /// The projection's parameter along the edge: 0 at `o1`, 1 at `o2`.
    s: f64,
    dist_sq_line: f64,
}

impl<'a> EdgeView<'a> {
    fn new(obstacles: &'a Obstacles, i: usize, me: &OrcaAgent) -> Self {
        let (i1, i2) = (i, obstacles.vertices[i].next);
        let (o1, o2) = (&obstacles.vertices[i1], &obstacles.vertices[i2]);
        let rel1 = o1.point - me.position;
        let rel2 = o2.point - me.position;
        let radius = me.radius;
        let edge = o2.point - o1.point;
        let s = -rel1.dot(&edge) / edge.norm_squared();
        EdgeView {
            i1,
            i2,
            o1,
            o2,
            rel1,
            rel2,
            radius,
            radius_sq: radius * radius,
            dist_sq1: rel1.norm_squared(),
            dist_sq2: rel2.norm_squared(),
            s,
            dist_sq_line: (-rel1 - edge * s).norm_squared(),
        }
    }

    /// Both ends lie beyond the cut-off of one of `lines`.
    fn covered(&self, lines: &[Line], inv_horizon: f64) -> bool {
        let scaled_radius = self.radius * inv_horizon;
        lines.iter().any(|l| {
            det(self.rel1 * inv_horizon - l.point, l.direction) - scaled_radius >= -EPSILON
                && det(self.rel2 * inv_horizon - l.point, l.direction) - scaled_radius >= -EPSILON
        })
    }

    /// Already touching the obstacle: forbid any velocity with a component into it. `Some` with
    /// the edge's answer (a line, or nothing when a neighbouring edge handles it) when touching.
    fn touching(&self) -> Option<Option<Line>> {
        let (o1, o2) = (self.o1, self.o2);
        let away_from =
            |rel: Vec2| unit_or(Vec2::new(-rel.y, rel.x), Vec2::new(-o1.unit_dir.y, o1.unit_dir.x));
        let origin_line = |direction: Vec2| Line { point: Vec2::zeros(), direction };
        if self.s < 0.0 && self.dist_sq1 <= self.radius_sq {
            return Some(o1.is_convex.then(|| origin_line(away_from(self.rel1))));
        }
        if self.s > 1.0 && self.dist_sq2 <= self.radius_sq {
            // A non-convex right vertex, or one the next edge will handle, adds nothing here.
            return Some(
                (o2.is_convex && det(self.rel2, o2.unit_dir) >= 0.0)
                    .then(|| origin_line(away_from(self.rel2))),
            );
        }
        if (0.0..1.0).contains(&self.s) && self.dist_sq_line <= self.radius_sq {
            return Some(Some(origin_line(-o1.unit_dir)));
        }
        None
    }

    /// The velocity obstacle's legs when the agent does not touch the edge. Seen obliquely, both
    /// legs come from one vertex; at a non-convex vertex the leg continues the cut-off line. `None`
    /// when the edge is seen obliquely past a non-convex vertex (it adds nothing).
    fn legs(&self) -> Option<Legs<'a>> {
        let leg = |dist_sq: f64| (dist_sq - self.radius_sq).max(0.0).sqrt();
        let (rel1, rel2, radius) = (self.rel1, self.rel2, self.radius);
        let (i1, i2, o1, o2) = (self.i1, self.i2, self.o1, self.o2);
        Some(if self.s < 0.0 && self.dist_sq_line <= self.radius_sq {
            if !o1.is_convex {
                return None;
            }
            let left = tangent_left(rel1, leg(self.dist_sq1), radius, self.dist_sq1);
            let right = tangent_right(rel1, leg(self.dist_sq1), radius, self.dist_sq1);
            Legs { i1, i2: i1, o1, o2: o1, left, right, left_foreign: false, right_foreign: false }
        } else if self.s > 1.0 && self.dist_sq_line <= self.radius_sq {
            if !o2.is_convex {
                return None;
            }
            let left = tangent_left(rel2, leg(self.dist_sq2), radius, self.dist_sq2);
            let right = tangent_right(rel2, leg(self.dist_sq2), radius, self.dist_sq2);
            Legs { i1: i2, i2, o1: o2, o2, left, right, left_foreign: false, right_foreign: false }
        } else {
            let left = if o1.is_convex {
                tangent_left(rel1, leg(self.dist_sq1), radius, self.dist_sq1)
            } else {
                -o1.unit_dir
            };
            let right = if o2.is_convex {
                tangent_right(rel2, leg(self.dist_sq2), radius, self.dist_sq2)
            } else {
                o1.unit_dir
            };
            Legs { i1, i2, o1, o2, left, right, left_foreign: false, right_foreign: false }
        })
    }
}

/// The velocity obstacle's two legs, leaving vertices `i1` (left) and `i2` (right; the same vertex
/// when the edge is seen obliquely), and whether each was replaced by a neighbouring edge's.
struct Legs<'a> {
    i1: usize,
    i2: usize,
    o1: &'a ObstacleVertex,
    o2: &'a ObstacleVertex,
    left: Vec2,
    right: Vec2,
    left_foreign: bool,
    right_foreign: bool,
}

impl Legs<'_> {
    /// The line nearest the agent's current velocity on the velocity obstacle's boundary: a
    /// cut-off circle's tangent, the cut-off segment, or a leg (none for a foreign leg).
    fn project(&self, me: &OrcaAgent, inv_horizon: f64) -> Option<Line> {
        let scaled_radius = me.radius * inv_horizon;
        let same_vertex = self.i1 == self.i2;
        let left_cutoff = (self.o1.point - me.position) * inv_horizon;
        let right_cutoff = (self.o2.point - me.position) * inv_horizon;
        let cutoff_vec = right_cutoff - left_cutoff;
        let v = me.velocity;
        let (left_leg, right_leg) = (self.left, self.right);

        let t =
            if same_vertex { 0.5 } else { (v - left_cutoff).dot(&cutoff_vec) / cutoff_vec.norm_squared() };
        let t_left = (v - left_cutoff).dot(&left_leg);
        let t_right = (v - right_cutoff).dot(&right_leg);

        // Current velocity projects onto a cut-off circle: the line is that circle's tangent.
        let circle_tangent = |centre: Vec2| {
            let unit_w = unit_or(v - centre, -unit_or(centre, Vec2::new(1.0, 0.0)));
            Line { point: centre + unit_w * scaled_radius, direction: Vec2::new(unit_w.y, -unit_w.x) }
        };
        if (t < 0.0 && t_left < 0.0) || (same_vertex && t_left < 0.0 && t_right < 0.0) {
            return Some(circle_tangent(left_cutoff));
        }
        if t > 1.0 && t_right < 0.0 {
            return Some(circle_tangent(right_cutoff));
        }

        // Otherwise project onto whichever of cut-off segment, left leg and right leg is nearest.
        let dist_sq_cutoff = if !(0.0..=1.0).contains(&t) || same_vertex {
            f64::INFINITY
        } else {
            (v - (left_cutoff + cutoff_vec * t)).norm_squared()
        };
        let dist_sq_left =
            if t_left < 0.0 { f64::INFINITY } else { (v - (left_cutoff + left_leg * t_left)).norm_squared() };
        let dist_sq_right = if t_right < 0.0 {
            f64::INFINITY
        } else {
            (v - (right_cutoff + right_leg * t_right)).norm_squared()
        };
        let shifted = |base: Vec2, direction: Vec2| Line {
            point: base + Vec2::new(-direction.y, direction.x) * scaled_radius,
            direction,
        };

        if dist_sq_cutoff <= dist_sq_left && dist_sq_cutoff <= dist_sq_right {
            Some(shifted(left_cutoff, -self.o1.unit_dir))
        } else if dist_sq_left <= dist_sq_right {
            (!self.left_foreign).then(|| shifted(left_cutoff, left_leg))
        } else {
            (!self.right_foreign).then(|| shifted(right_cutoff, -right_leg))
        }
    }
}

/// Which side of a splitting line an edge lies on; `Both(true)` when it crosses the line starting
/// from the left.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Side {
    Left,
    Right,
    Both(bool),
}

/// Squared distance from `p` to segment `a`-`b`, computed as RVO2 does. Unlike
/// `geometry::dist_sq_point_segment` it measures to `b` itself past the end, so two edges that share
/// their nearest vertex tie exactly and keep RVO2's order.
fn dist_sq_to_segment(a: Vec2, b: Vec2, p: Vec2) -> f64 {
    let r = (p - a).dot(&(b - a)) / (b - a).norm_squared();
    if r < 0.0 {
        (p - a).norm_squared()
    } else if r > 1.0 {
        (p - b).norm_squared()
    } else {
        (p - (a + (b - a) * r)).norm_squared()
    }
}

/// Twice the signed area: positive for counter-clockwise vertex order.
fn signed_area(points: &[Vec2]) -> f64 {
    let n = points.len();
    (0..n).map(|k| det(points[k], points[(k + 1) % n])).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(cx: f64, cy: f64, half: f64) -> Vec<Vec2> {
        vec![
            Vec2::new(cx - half, cy - half),
            Vec2::new(cx + half, cy - half),
            Vec2::new(cx + half, cy + half),
            Vec2::new(cx - half, cy + half),
        ]
    }

    #[test]
    fn polygons_with_fewer_than_two_vertices_are_refused() {
        let err = Obstacles::new(&[square(0.0, 0.0, 1.0), vec![Vec2::new(1.0, 1.0)]]).unwrap_err();
        assert_eq!(err, ObstacleError::TooFewVertices { polygon: 1, count: 1 });
        assert!(Obstacles::new(&[vec![]]).is_err());
    }

    #[test]
    fn non_finite_and_repeated_vertices_are_refused() {
        let mut bad = square(0.0, 0.0, 1.0);
        bad[2].x = f64::NAN;
        assert_eq!(Obstacles::new(&[bad]).unwrap_err(), ObstacleError::NonFinite { polygon: 0, vertex: 2 });
        let mut repeated = square(0.0, 0.0, 1.0);
        repeated[3] = repeated[0];
        assert_eq!(
            Obstacles::new(&[repeated]).unwrap_err(),
            ObstacleError::ZeroLengthEdge { polygon: 0, vertex: 0 }
        );
    }

    #[test]
    fn a_counter_clockwise_square_keeps_its_order_and_is_convex_everywhere() {
        let obstacles = Obstacles::new(&[square(0.0, 0.0, 1.0)]).unwrap();
        let v = obstacles.vertices();
        assert_eq!(v.len(), 4);
        assert_eq!(v[0].point, Vec2::new(-1.0, -1.0));
        assert!(v.iter().all(|v| v.is_convex));
        assert_eq!(v[0].unit_dir, Vec2::new(1.0, 0.0));
        assert_eq!((v[0].next, v[0].prev), (1, 3));
        assert_eq!((v[3].next, v[3].prev), (0, 2));
    }

    #[test]
    fn a_clockwise_square_is_reversed_to_counter_clockwise() {
        let mut cw = square(5.0, 0.0, 1.0);
        cw.reverse();
        let obstacles = Obstacles::new(&[square(0.0, 0.0, 1.0), cw]).unwrap();
        let v = &obstacles.vertices()[4..];
        assert!(signed_area(&v.iter().map(|v| v.point).collect::<Vec<_>>()) > 0.0);
        assert!(v.iter().all(|v| v.is_convex && v.polygon == 1));
        assert_eq!((v[0].next, v[0].prev), (5, 7));
    }

    #[test]
    fn an_l_shape_has_exactly_one_non_convex_vertex() {
        let l = vec![
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 1.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(1.0, 2.0),
            Vec2::new(0.0, 2.0),
        ];
        let obstacles = Obstacles::new(&[l]).unwrap();
        let concave: Vec<usize> =
            obstacles.vertices().iter().enumerate().filter(|(_, v)| !v.is_convex).map(|(i, _)| i).collect();
        assert_eq!(concave, vec![3]);
    }

    #[test]
    fn a_two_vertex_polygon_is_a_segment_with_two_opposed_convex_edges() {
        let obstacles = Obstacles::new(&[vec![Vec2::new(0.0, 0.0), Vec2::new(3.0, 0.0)]]).unwrap();
        let v = obstacles.vertices();
        assert_eq!(v.len(), 2);
        assert!(v[0].is_convex && v[1].is_convex);
        assert_eq!((v[0].next, v[0].prev, v[1].next, v[1].prev), (1, 1, 0, 0));
        assert_eq!(v[0].unit_dir, -v[1].unit_dir);
    }

    #[test]
    fn only_edges_facing_the_agent_and_within_range_are_selected() {
        let obstacles = Obstacles::new(&[square(0.0, 0.0, 1.0)]).unwrap();
        let mut near = Vec::new();
        // Below the square: only the bottom edge (vertex 0 -> 1) faces the agent.
        obstacles.select_near(Vec2::new(0.0, -3.0), 25.0, &mut near);
        assert_eq!(near.iter().map(|n| n.1).collect::<Vec<_>>(), vec![0]);
        // Below-right: bottom and right edges face it, equally near, kept in edge order.
        obstacles.select_near(Vec2::new(3.0, -3.0), 25.0, &mut near);
        assert_eq!(near.iter().map(|n| n.1).collect::<Vec<_>>(), vec![0, 1]);
        // Out of range: nothing.
        obstacles.select_near(Vec2::new(0.0, -30.0), 25.0, &mut near);
        assert!(near.is_empty());
    }

    #[test]
    fn an_agent_pressed_against_an_edge_may_not_move_into_it() {
        let obstacles = Obstacles::new(&[square(0.0, 0.0, 1.0)]).unwrap();
        let me = OrcaAgent {
            position: Vec2::new(0.0, -1.2),
            velocity: Vec2::new(0.0, 1.0),
            pref_velocity: Vec2::new(0.0, 1.0),
            radius: 0.3,
            max_speed: 1.0,
        };
        let mut near = Vec::new();
        let mut lines = Vec::new();
        obstacles.push_lines(&me, &OrcaParams::default(), &mut near, &mut lines);
        assert_eq!(lines.len(), 1);
        assert!(lines[0].violation(Vec2::new(0.0, 0.5)) > 0.0);
        assert!(lines[0].violation(Vec2::new(0.7, 0.0)) <= 0.0);
    }
}
