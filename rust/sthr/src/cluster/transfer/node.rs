//! One end's geometry at a time node of a cluster transfer, everything but visibility: the
//! members' world frames and centroids under their objects' rigid motions (seed §3.3), the
//! receiver's sample points, and the emitter's geometric factors at each point (seed §3.5).

use super::members::{face_jitter, Members};
use crate::geometry::{point_to_polygon, PlacedFace};
use crate::hierarchy::{ElemId, Hierarchy};
use crate::transport::Transport;
use glam::DVec3;

/// A member's placed polygon: corners, corner count, normal, two-sidedness.
type PlacedPolygon = ([DVec3; 4], usize, DVec3, bool);

/// One end's geometry at one time node of a cluster transfer: everything but visibility.
///
/// When every member of both ends is static it is the same at every node (a static member is
/// placed by one fixed affine map, so its centroid and normal are the same numbers at any t):
/// [`Transport::cluster_transfer`] then computes it once and casts only the shadow rays per node.
pub(super) struct NodeGeom {
    /// Receiver sample points: (point, normal, patch, weight).
    pub(super) pts: Vec<(DVec3, DVec3, u32, f64)>,
    /// Per receiver point: the emitter's geometric factors (see [`PointGeom`]).
    pub(super) per_pt: Vec<PointGeom>,
    /// For a cluster emitter: its member centroids (the shadow-ray targets).
    pub(super) emit_at: Vec<DVec3>,
    /// For a face emitter: its placement.
    pub(super) face: Option<PlacedFace>,
    /// For a cluster receiver: each member's irradiance factor E_i without visibility.
    pub(super) e_i: Vec<f64>,
    /// For a cluster receiver: E_i weighted by the emitter members' brightness (the shares).
    pub(super) e_beta: Vec<f64>,
}

/// Geometric factors from the emitter at one receiver point x with normal n.
pub(super) struct PointGeom {
    /// For a cluster emitter: g_j = A_j cosθ_x cosθ_j / (π r_j²) per member j (empty for a face).
    pub(super) geos: Vec<f64>,
    /// Σ_j g_j for a cluster emitter; the point-to-polygon factor F(x, n → P_l) for a face.
    pub(super) total: f64,
    /// For a cluster emitter: the members that get the shadow rays of Ṽ, each with the share
    /// of Σ_j β_j g_j it stands for: eight picks at the quantiles of the cumulative β_j g_j in
    /// member order ([`crate::cluster::quantile_picks`]), a stratified sample of the members
    /// by what they send to x.
    pub(super) picks: Vec<(usize, f64)>,
}

impl Transport {
    /// World centroid (corner mean) and unit normal of element `e` at time t.
    pub(crate) fn centroid_at(&self, h: &Hierarchy, e: ElemId, t: f64) -> (DVec3, DVec3) {
        let el = h.get(e);
        let f = self.place(el.patch, t);
        (f.centroid(&el.region), f.normal)
    }

    /// World centroid x̄ᵢ(t) and unit normal nᵢ(t) of every member of a cluster at time t, in
    /// member order, with one motion evaluation M(t) per motion group rather than one per member
    /// (seed §3.3: a cluster's surfaces move with their objects' rigid motions). The values are
    /// exactly [`Transport::centroid_at`]'s: the same placement of the same corners under the
    /// same M(t).
    pub(crate) fn cluster_frames(
        &self,
        h: &Hierarchy,
        c: &crate::cluster::Cluster,
        t: f64,
    ) -> Vec<(DVec3, DVec3)> {
        let mut out = vec![(DVec3::ZERO, DVec3::ZERO); c.members.len()];
        for g in &c.groups {
            if let Some(fixed) = &g.fixed {
                for (&i, f) in g.members.iter().zip(fixed) {
                    out[i as usize] = *f;
                }
            } else {
                let m = self.motions[g.motion as usize].at(t);
                for &i in &g.members {
                    let el = h.get(c.members[i as usize]);
                    let f = self.patches[el.patch as usize].place(&m);
                    out[i as usize] = (f.centroid(&el.region), f.normal);
                }
            }
        }
        out
    }

    /// Area-weighted mean of a cluster's member centroids, c = Σ A_j x̄_j / Σ A_j (the centre of
    /// an isotropic cluster emitter, seed §3.5), from [`Transport::cluster_frames`].
    fn frames_center(
        h: &Hierarchy,
        c: &crate::cluster::Cluster,
        frames: &[(DVec3, DVec3)],
    ) -> DVec3 {
        let mut s = DVec3::ZERO;
        let mut a = 0.0;
        for (&m, &(x, _)) in c.members.iter().zip(frames) {
            let w = h.get(m).area;
            s += w * x;
            a += w;
        }
        if a > 0.0 {
            s / a
        } else {
            0.5 * (c.lo + c.hi)
        }
    }

    /// Everything about a cluster link at time t that does not involve visibility: the
    /// receiver's sample points (for a cluster, members facing the emitter's centre), the
    /// geometric factors from the emitter at each point (and the members that get shadow rays),
    /// and a cluster receiver's member irradiance.
    pub(super) fn node_geom(
        &self,
        h: &Hierarchy,
        cl: &crate::cluster::Clusters,
        k: u32,
        l: u32,
        t: f64,
        beta: &[f64],
    ) -> NodeGeom {
        use crate::cluster::is_cluster;
        let fk = is_cluster(k).then(|| self.cluster_frames(h, cl.get(k), t));
        let fl = is_cluster(l).then(|| self.cluster_frames(h, cl.get(l), t));
        let c_emit = match &fl {
            Some(f) => Self::frames_center(h, cl.get(l), f),
            None => self.centroid_at(h, l, t).0,
        };
        let pts: Vec<(DVec3, DVec3, u32, f64)> = if let Some(fk) = &fk {
            // Sample the members that face the emitter and reflect (the others pass no light
            // on, and rays from those facing away would cross their own object).
            let recv_members = &cl.get(k).members;
            let facing: Vec<usize> = (0..recv_members.len())
                .filter(|&i| {
                    let (x, n) = fk[i];
                    let p = &self.patches[h.get(recv_members[i]).patch as usize];
                    p.rho.iter().any(|r| *r > 0.0) && (p.two_sided || n.dot(c_emit - x) > 0.0)
                })
                .collect();
            let candidates: Vec<usize> = if facing.is_empty() {
                (0..recv_members.len()).collect()
            } else {
                facing
            };
            // Eight points, spread over the candidates by area (a large member gets several):
            // each at a jittered place of its face fixed in the face's own frame, not at its
            // centroid, which an object in front of the face's middle (a lamp under a ceiling)
            // can hide entirely.
            let weight: Vec<f64> = candidates
                .iter()
                .map(|&i| h.get(recv_members[i]).area.max(1e-300))
                .collect();
            let total: f64 = weight.iter().sum();
            let mut pts = Vec::with_capacity(8);
            for (j, share) in crate::cluster::quantile_picks(&weight, 8) {
                let i = candidates[j];
                let el = h.get(recv_members[i]);
                let count = ((share / total * 8.0).round() as usize).max(1);
                let face = self.place(el.patch, t);
                for q in 0..count {
                    let (mut a, mut b) = face_jitter(el.patch, q as u64);
                    if el.region.is_tri() && a + b > 1.0 {
                        (a, b) = (1.0 - a, 1.0 - b);
                    }
                    let x = face.point(el.region.to_face(a, b));
                    // The member's own normal (turned towards the emitter on a two-sided
                    // member): the emitter members' weights and Ṽ are then what this member
                    // receives. (With the normal towards the emitter's centre, every sample
                    // point weighed the emitter's members as a receiver facing them all would,
                    // and the mix of their radiance was off by up to 5 % on the walls of a room.)
                    let normal = if self.patches[el.patch as usize].two_sided
                        && face.normal.dot(c_emit - x) < 0.0
                    {
                        -face.normal
                    } else {
                        face.normal
                    };
                    pts.push((x, normal, el.patch, share / total / count as f64));
                }
            }
            pts
        } else {
            let ek = h.get(k);
            let f = self.place(ek.patch, t);
            self.receiver_points(&f, &ek.region, f64::INFINITY, false)
                .into_iter()
                .map(|(x, wt)| (x, f.normal, ek.patch, wt))
                .collect()
        };
        let mut emit_at = Vec::new();
        let mut face = None;
        let per_pt: Vec<PointGeom> = if let Some(fl) = &fl {
            // Oriented emission (delayed pull): each member j contributes
            // A_j cosθ_j cosθ_x / (π r_j²) · Ṽ.
            let c = cl.get(l);
            let geo_members = Members::new(c.members.iter().zip(fl).map(|(&e, &(y, ny))| {
                (
                    y,
                    ny,
                    h.get(e).area,
                    self.patches[h.get(e).patch as usize].two_sided,
                )
            }));
            emit_at = fl.iter().map(|&(y, _)| y).collect();
            // The placed polygons of the members some sample point is near, placed once.
            let polygons: Vec<std::cell::OnceCell<PlacedPolygon>> = (0..c.members.len())
                .map(|_| std::cell::OnceCell::new())
                .collect();
            pts.iter()
                .map(|&(x, n, _, _)| {
                    let exact = |j: usize| {
                        let (poly, cnt, normal, two) = polygons[j].get_or_init(|| {
                            let el = h.get(c.members[j]);
                            let f = self.place(el.patch, t);
                            let (poly, cnt) = f.polygon(&el.region);
                            (
                                poly,
                                cnt,
                                f.normal,
                                self.patches[el.patch as usize].two_sided,
                            )
                        });
                        point_to_polygon(x, n, &poly[..*cnt], *normal, *two)
                    };
                    let geos = geo_members.factors_to(x, n, &exact);
                    let total: f64 = geos.iter().sum();
                    // Eight stratified picks by β_j g_j. (The eight largest contributors are
                    // a biased sample: from under a lamp hung below a ceiling they are the
                    // ceiling faces the lamp hides.)
                    let picks = if total > 0.0 {
                        let carried: Vec<f64> = geos.iter().zip(beta).map(|(g, b)| b * g).collect();
                        crate::cluster::quantile_picks(&carried, 8)
                    } else {
                        Vec::new()
                    };
                    PointGeom { geos, total, picks }
                })
                .collect()
        } else {
            let el = h.get(l);
            let f = self.place(el.patch, t);
            let (poly, cnt) = f.polygon(&el.region);
            let two = self.patches[el.patch as usize].two_sided;
            face = Some(f);
            pts.iter()
                .map(|&(x, n, _, _)| PointGeom {
                    geos: Vec::new(),
                    total: point_to_polygon(x, n, &poly[..cnt], f.normal, two),
                    picks: Vec::new(),
                })
                .collect()
        };
        // Each receiving member's geometric irradiance factor (every emitter member by its
        // area: the magnitude, consistent with the emitter's mix of all its members) and the
        // same weighted by what the emitter's members send (the distribution over members).
        let (e_i, e_beta) = match &fk {
            Some(fk) => {
                let emit = fl.as_deref().unwrap_or(&[]);
                let ones = vec![1.0; beta.len()];
                let geo = self.member_irradiance(h, cl, k, fk, l, emit, face.as_ref(), &ones);
                let weighted = if is_cluster(l) {
                    self.member_irradiance(h, cl, k, fk, l, emit, face.as_ref(), beta)
                } else {
                    geo.clone()
                };
                (geo, weighted)
            }
            None => (Vec::new(), Vec::new()),
        };
        NodeGeom {
            pts,
            per_pt,
            emit_at,
            face,
            e_i,
            e_beta,
        }
    }
}
