/* posegraph.cpp - the global poses of a scan from its pairwise edges.
 *
 * A full turn is 24-36 poses with k->k+1, k->k+2 and last->first edges: a
 * few hundred unknowns in a banded system with one loop. The normal
 * equations are solved with Eigen's sparse Cholesky (LDL^T, AMD ordering),
 * so that a 1-degree scan of 360 poses costs no more than its edges do.
 *
 * Unknowns: poses 1..n-1, each perturbed on the right, R <- R Exp(phi),
 * t <- t + R rho (first order the same as SE(3)'s right perturbation).
 * Pose 0 is the reference and stays as given.
 *
 * Residual of an edge i->j measuring Z (pose of j in i), with A = Ti^-1 Tj:
 *     e_rot   = Log(Rz^T R_A)
 *     e_trans = Rz^T (t_A - t_z)
 * weighted by w_rot and w_trans. Jacobians, with Jr^-1 = jr_inv(e_rot):
 *     d e_rot   / d phi_j = Jr^-1           d e_rot   / d phi_i = -Jr^-1 R_A^T
 *     d e_trans / d rho_j = Rz^T R_A        d e_trans / d rho_i = -Rz^T
 *     d e_trans / d phi_i = Rz^T [t_A]x
 * Levenberg-Marquardt (diagonal damping) on the sum of weighted squares;
 * a chain with one loop spreads the loop's misfit over every edge in
 * proportion to their weights, which is what a full turn's loop closure asks. */
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <vector>

#include <Eigen/Core>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>

#include "tofmosaic/vision/vision.h"
#include "vision/lie.h"

namespace {

using tm_lie::Pose;

struct Edge {
	int i, j;
	Pose z;
	double wr, wt;
};

struct Misfit {
	double rot, trans; /* [rad], [m] */
};

void residual(const Pose &Ti, const Pose &Tj, const Edge &e, Eigen::Matrix<double, 6, 1> *r, Pose *A)
{
	A->R = Ti.R.transpose() * Tj.R;
	A->t = Ti.R.transpose() * (Tj.t - Ti.t);
	r->head<3>() = tm_lie::log_so3(e.z.R.transpose() * A->R);
	r->tail<3>() = e.z.R.transpose() * (A->t - e.z.t);
}

double cost(const std::vector<Pose> &T, const std::vector<Edge> &E)
{
	double c = 0;
	for (const Edge &e : E) {
		Eigen::Matrix<double, 6, 1> r;
		Pose A;
		residual(T[e.i], T[e.j], e, &r, &A);
		c += e.wr * r.head<3>().squaredNorm() + e.wt * r.tail<3>().squaredNorm();
	}
	return c;
}

/* The worst rotation and the worst translation misfit over the edges. */
Misfit worst(const std::vector<Pose> &T, const std::vector<Edge> &E)
{
	Misfit m = { 0, 0 };
	for (const Edge &e : E) {
		Eigen::Matrix<double, 6, 1> r;
		Pose A;
		residual(T[e.i], T[e.j], e, &r, &A);
		m.rot = std::max(m.rot, r.head<3>().norm());
		m.trans = std::max(m.trans, r.tail<3>().norm());
	}
	return m;
}

/* Every pose reachable from pose 0 (otherwise the system is singular). */
bool connected(int n, const std::vector<Edge> &E)
{
	std::vector<int> parent(n);
	for (int k = 0; k < n; k++)
		parent[k] = k;
	auto find = [&](int k) {
		while (parent[k] != k)
			k = parent[k] = parent[parent[k]];
		return k;
	};
	for (const Edge &e : E)
		parent[find(e.i)] = find(e.j);
	for (int k = 1; k < n; k++)
		if (find(k) != find(0))
			return false;
	return true;
}

/* The unknowns of pose k start at col(k), or -1 for the fixed pose 0. */
int col(int k)
{
	return k == 0 ? -1 : 6 * (k - 1);
}

using Sparse = Eigen::SparseMatrix<double>;

/* H = J^T W J (sparse: one 6x6 block per pose and per edge) and g = J^T W r. */
void build(const std::vector<Pose> &T, const std::vector<Edge> &E, int dim, Sparse *H, Eigen::VectorXd *g)
{
	std::vector<Eigen::Triplet<double>> trip;
	trip.reserve(E.size() * 4 * 36);
	g->setZero();
	for (const Edge &e : E) {
		Eigen::Matrix<double, 6, 1> r;
		Pose A;
		residual(T[e.i], T[e.j], e, &r, &A);
		Eigen::Matrix3d Jinv = tm_lie::jr_inv(r.head<3>());
		Eigen::Matrix3d RzT = e.z.R.transpose();
		/* Jacobian blocks, columns (phi, rho) */
		Eigen::Matrix<double, 6, 6> Ji = Eigen::Matrix<double, 6, 6>::Zero(), Jj = Ji;
		Ji.block<3, 3>(0, 0) = -Jinv * A.R.transpose();
		Ji.block<3, 3>(3, 0) = RzT * tm_lie::hat(A.t);
		Ji.block<3, 3>(3, 3) = -RzT;
		Jj.block<3, 3>(0, 0) = Jinv;
		Jj.block<3, 3>(3, 3) = RzT * A.R;
		Eigen::Matrix<double, 6, 1> w;
		w << e.wr, e.wr, e.wr, e.wt, e.wt, e.wt;
		const Eigen::Matrix<double, 6, 6> *J[2] = { &Ji, &Jj };
		int c[2] = { col(e.i), col(e.j) };
		for (int a = 0; a < 2; a++) {
			if (c[a] < 0)
				continue;
			Eigen::Matrix<double, 6, 6> JtW = J[a]->transpose() * w.asDiagonal();
			g->segment<6>(c[a]) += JtW * r;
			for (int b = 0; b < 2; b++) {
				if (c[b] < 0)
					continue;
				Eigen::Matrix<double, 6, 6> blk = JtW * *J[b];
				for (int u = 0; u < 6; u++)
					for (int v = 0; v < 6; v++)
						trip.emplace_back(c[a] + u, c[b] + v, blk(u, v));
			}
		}
	}
	/* every pose is on an edge (connected()), so every diagonal entry exists */
	H->resize(dim, dim);
	H->setFromTriplets(trip.begin(), trip.end());
}

std::vector<Pose> step(const std::vector<Pose> &T, const Eigen::VectorXd &dx)
{
	std::vector<Pose> out = T;
	for (size_t k = 1; k < T.size(); k++) {
		Eigen::Vector3d phi = dx.segment<3>(col((int)k)), rho = dx.segment<3>(col((int)k) + 3);
		out[k].t = T[k].t + T[k].R * rho;
		out[k].R = T[k].R * tm_lie::exp_so3(phi);
	}
	return out;
}

int optimize(struct tm_pose *poses, int n, const struct vis_edge *edges, int nedges, struct vis_loop_report *rep)
{
	if (rep)
		*rep = vis_loop_report{};
	if (!poses || n < 1 || nedges < 0 || (nedges > 0 && !edges))
		return -EINVAL;
	std::vector<Pose> T(n);
	for (int k = 0; k < n; k++)
		if (!tm_lie::from_c(poses[k], &T[k]))
			return -EINVAL;
	std::vector<Edge> E;
	E.reserve(nedges);
	for (int k = 0; k < nedges; k++) {
		const struct vis_edge &ve = edges[k];
		Edge e;
		if (ve.from < 0 || ve.from >= n || ve.to < 0 || ve.to >= n || ve.from == ve.to)
			return -EINVAL;
		if (!(ve.w_rot > 0) || !(ve.w_trans > 0) || !std::isfinite(ve.w_rot) || !std::isfinite(ve.w_trans))
			return -EINVAL;
		if (!tm_lie::from_c(ve.rel, &e.z))
			return -EINVAL;
		e.i = ve.from;
		e.j = ve.to;
		e.wr = ve.w_rot;
		e.wt = ve.w_trans;
		E.push_back(e);
	}
	if (!connected(n, E))
		return -EINVAL;

	Misfit before = worst(T, E);
	int iterations = 0;
	if (n > 1) {
		const int dim = 6 * (n - 1);
		const int max_iter = 100;
		Sparse H;
		Eigen::VectorXd g(dim);
		Eigen::SimplicialLDLT<Sparse> ldlt;
		double c = cost(T, E), lambda = 1e-6;
		while (iterations < max_iter) {
			iterations++;
			build(T, E, dim, &H, &g);
			if (iterations == 1)
				ldlt.analyzePattern(H); /* the pattern is the graph's: it never changes */
			Eigen::VectorXd diag = H.diagonal();
			bool accepted = false;
			double dxmax = 0;
			for (int tries = 0; tries < 20 && !accepted; tries++) {
				Sparse Hd = H;
				for (int k = 0; k < dim; k++)
					Hd.coeffRef(k, k) += lambda * std::max(diag[k], 1e-12);
				ldlt.factorize(Hd);
				if (ldlt.info() != Eigen::Success)
					return -EIO;
				Eigen::VectorXd dx = ldlt.solve(-g);
				if (!dx.allFinite())
					return -EIO;
				dxmax = dx.cwiseAbs().maxCoeff();
				std::vector<Pose> T2 = step(T, dx);
				double c2 = cost(T2, E);
				if (c2 <= c) {
					accepted = true;
					T.swap(T2);
					/* converged: the cost stopped moving at double precision */
					bool flat = c - c2 <= 1e-14 * c + 1e-300;
					c = c2;
					lambda = std::max(lambda * 0.1, 1e-12);
					if (flat)
						dxmax = 0;
				} else {
					lambda *= 10;
				}
			}
			if (!accepted || dxmax < 1e-12)
				break;
		}
	}
	Misfit after = worst(T, E);

	for (int k = 1; k < n; k++)
		tm_lie::to_c(T[k], &poses[k]);
	if (rep) {
		rep->before_deg = before.rot * 180.0 / M_PI;
		rep->before_m = before.trans;
		rep->after_deg = after.rot * 180.0 / M_PI;
		rep->after_m = after.trans;
		rep->iterations = iterations;
	}
	return 0;
}

} // namespace

int vis_optimize_poses(struct tm_pose *poses, int n, const struct vis_edge *edges, int nedges,
		       struct vis_loop_report *rep)
{
	try {
		return optimize(poses, n, edges, nedges, rep);
	} catch (...) {
		return -EIO;
	}
}
