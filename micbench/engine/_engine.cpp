// micbench's compiled loop: the planar plant, the built-in controllers (MIC, OIC, IC), their
// contact-force estimators and the sampled loop of micbench/sim.py, in C++ on Pinocchio's
// own algorithms (the Python plant calls them through its bindings; see dynamics_terms for the one
// place where the set of algorithms differs, not the quantities).
//
// It is an engine, not a second model: every constant comes from the Python objects
// (micbench/fastloop.py reads them off the Plant and the Controller and passes them here), and
// the model is rebuilt joint by joint and frame by frame from the Python Pinocchio model, so
// frame ids, inertias and placements are the same numbers. What is here is only what the Python
// hot path does per sample: Plant._terms/_qdd/solve, sim._rk_step, Controller.step of the three
// built-ins and the estimators of controllers/estimators.py. tests/test_engine.py runs every
// scenario on both engines and compares them sample by sample.
//
// Header-only Pinocchio (no PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION): the extension links to no
// Pinocchio library, so it does not depend on the ABI of the installed `pin` wheel.

#if __has_include(<pinocchio/multibody.hpp>)  // Pinocchio 4's layout
#include <algorithm>
#include <pinocchio/multibody.hpp>
#else                                         // Pinocchio 3's
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/joint/joints.hpp>
#endif
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/contact-dynamics.hpp>

#include <pybind11/pybind11.h>
#include <pybind11/eigen.h>
#include <pybind11/stl.h>
#include <pybind11/numpy.h>

#include <array>
#include <memory>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>
#include <stdexcept>

#ifndef MICBENCH_MIRRORED_SOURCES
#define MICBENCH_MIRRORED_SOURCES ""
#endif

namespace py = pybind11;
using Eigen::MatrixXd;
using Eigen::VectorXd;
using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
typedef Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> RowMatrixXd;

namespace {

// The joints micbench's model builder makes (plant/model.py, plant/building.py): a planar body's PX, PY, RZ; a
// spatial body's Translation and SphericalZYX (or a free flyer); the arms' revolute joints about an axis of their
// frame or any axis (URDF). Pinocchio's algorithms are templates over the variant of joint types a model may hold;
// with these nine instead of its default 25 (helical, mimic, composite, ellipsoid...), every algorithm is
// instantiated for nine types: the compile takes a fraction of the time and each joint visit dispatches over fewer.
template<typename Scalar_, int Options_>
struct JointCollectionTpl {
  typedef Scalar_ Scalar;
  static constexpr int Options = Options_;
  typedef pinocchio::JointModelRevoluteTpl<Scalar, Options, 0> JointModelRX;
  typedef pinocchio::JointModelRevoluteTpl<Scalar, Options, 1> JointModelRY;
  typedef pinocchio::JointModelRevoluteTpl<Scalar, Options, 2> JointModelRZ;
  typedef pinocchio::JointModelRevoluteUnalignedTpl<Scalar, Options> JointModelRevoluteUnaligned;
  typedef pinocchio::JointModelPrismaticTpl<Scalar, Options, 0> JointModelPX;
  typedef pinocchio::JointModelPrismaticTpl<Scalar, Options, 1> JointModelPY;
  typedef pinocchio::JointModelTranslationTpl<Scalar, Options> JointModelTranslation;
  typedef pinocchio::JointModelSphericalZYXTpl<Scalar, Options> JointModelSphericalZYX;
  typedef pinocchio::JointModelFreeFlyerTpl<Scalar, Options> JointModelFreeFlyer;
#if PINOCCHIO_MAJOR_VERSION >= 4  // (Pinocchio 4's model asks every collection for its mimic joint; micbench makes none)
  typedef pinocchio::JointModelMimicTpl<Scalar, Options, ::JointCollectionTpl> JointModelMimic;
  typedef pinocchio::JointDataMimicTpl<Scalar, Options, ::JointCollectionTpl> JointDataMimic;
#define MICBENCH_MIMIC , boost::recursive_wrapper<JointModelMimic>
#define MICBENCH_MIMIC_DATA , boost::recursive_wrapper<JointDataMimic>
#else
#define MICBENCH_MIMIC
#define MICBENCH_MIMIC_DATA
#endif
  typedef boost::variant<JointModelRX, JointModelRY, JointModelRZ, JointModelRevoluteUnaligned, JointModelPX, JointModelPY,
                         JointModelTranslation, JointModelSphericalZYX, JointModelFreeFlyer MICBENCH_MIMIC> JointModelVariant;
  typedef pinocchio::JointDataRevoluteTpl<Scalar, Options, 0> JointDataRX;
  typedef pinocchio::JointDataRevoluteTpl<Scalar, Options, 1> JointDataRY;
  typedef pinocchio::JointDataRevoluteTpl<Scalar, Options, 2> JointDataRZ;
  typedef pinocchio::JointDataRevoluteUnalignedTpl<Scalar, Options> JointDataRevoluteUnaligned;
  typedef pinocchio::JointDataPrismaticTpl<Scalar, Options, 0> JointDataPX;
  typedef pinocchio::JointDataPrismaticTpl<Scalar, Options, 1> JointDataPY;
  typedef pinocchio::JointDataTranslationTpl<Scalar, Options> JointDataTranslation;
  typedef pinocchio::JointDataSphericalZYXTpl<Scalar, Options> JointDataSphericalZYX;
  typedef pinocchio::JointDataFreeFlyerTpl<Scalar, Options> JointDataFreeFlyer;
  typedef boost::variant<JointDataRX, JointDataRY, JointDataRZ, JointDataRevoluteUnaligned, JointDataPX, JointDataPY,
                         JointDataTranslation, JointDataSphericalZYX, JointDataFreeFlyer MICBENCH_MIMIC_DATA> JointDataVariant;
};
using Model = pinocchio::ModelTpl<double, 0, JointCollectionTpl>;
using Data = pinocchio::DataTpl<double, 0, JointCollectionTpl>;

const pinocchio::ReferenceFrame LWA = pinocchio::LOCAL_WORLD_ALIGNED;
const int TASK_ROWS[3] = {0, 1, 5};

// --- small helpers -------------------------------------------------------------------------

template<typename T> T get(const py::dict & d, const char * key) { return d[key].cast<T>(); }

double wrap_angle(double a) {
  // Python's (a + pi) % (2 pi) - pi: the remainder takes the divisor's sign
  const double two_pi = 2.0 * M_PI;
  double r = std::fmod(a + M_PI, two_pi);
  if (r != 0.0 && (r < 0.0) != (two_pi < 0.0)) r += two_pi;
  return r - M_PI;
}

std::string fmt3(double t) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.3f", t);
  return buf;
}

std::string fmtg(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%g", x);
  return buf;
}

// seconds since ``start`` (the loop's own profile: plant, controller, record)
double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

struct NumericalFailure : std::runtime_error { using std::runtime_error::runtime_error; };

// the model, rebuilt from the Python model's joints, bodies and frames (same order, same ids)
Model build_model(const py::dict & spec) {
  Model model;
  auto joints = spec["joints"].cast<py::list>();
  for (auto item : joints) {
    auto j = item.cast<py::dict>();
    std::string type = get<std::string>(j, "type");
    int parent = get<int>(j, "parent");
    Eigen::Matrix4d P = get<Eigen::Matrix4d>(j, "placement");
    pinocchio::SE3 placement(P.topLeftCorner<3, 3>(), P.topRightCorner<3, 1>());
    std::string name = get<std::string>(j, "name");
    pinocchio::JointIndex id;
    if (type == "PX") id = model.addJoint(parent, pinocchio::JointModelPX(), placement, name);
    else if (type == "PY") id = model.addJoint(parent, pinocchio::JointModelPY(), placement, name);
    else if (type == "RZ") id = model.addJoint(parent, pinocchio::JointModelRZ(), placement, name);
    else if (type == "RX") id = model.addJoint(parent, pinocchio::JointModelRX(), placement, name);
    else if (type == "RY") id = model.addJoint(parent, pinocchio::JointModelRY(), placement, name);
    else if (type == "RevoluteUnaligned")
      id = model.addJoint(parent, pinocchio::JointModelRevoluteUnaligned(get<Vec3>(j, "axis")), placement, name);
    else if (type == "Translation") id = model.addJoint(parent, pinocchio::JointModelTranslation(), placement, name);
    else if (type == "SphericalZYX") id = model.addJoint(parent, pinocchio::JointModelSphericalZYX(), placement, name);
    else if (type == "FreeFlyer") id = model.addJoint(parent, pinocchio::JointModelFreeFlyer(), placement, name);
    else throw std::invalid_argument("micbench engine: unsupported joint type " + type);
    Vec3 lever = get<Vec3>(j, "lever");
    Eigen::Matrix3d I = get<Eigen::Matrix3d>(j, "inertia");
    model.inertias[id] = pinocchio::Inertia(get<double>(j, "mass"), lever, I);
  }
  auto frames = spec["frames"].cast<py::list>();
  for (auto item : frames) {
    auto f = item.cast<py::dict>();
    Eigen::Matrix4d P = get<Eigen::Matrix4d>(f, "placement");
    pinocchio::SE3 placement(P.topLeftCorner<3, 3>(), P.topRightCorner<3, 1>());
    int type = get<int>(f, "type");
    model.addFrame(pinocchio::Frame(get<std::string>(f, "name"), get<int>(f, "parent_joint"), get<int>(f, "parent_frame"),
                                    placement, static_cast<pinocchio::FrameType>(type)));
  }
  Eigen::Matrix<double, 6, 1> g = get<Eigen::Matrix<double, 6, 1>>(spec, "gravity");
  model.gravity = pinocchio::Motion(g);
  return model;
}

// What the plant and the controllers' model read at (q, v): the same quantities as the Python side's
// pinocchio.computeAllTerms + updateFramePlacements (M's upper triangle, nle, joint placements and Jacobians,
// frame placements, the velocities and bias accelerations behind getFrameClassicalAcceleration), from the
// algorithms that compute just these; computeAllTerms also fills the centroidal quantities, the CoM and its
// Jacobian, the energies and dJ, which nothing here reads (and which took half the plant's time)
void dynamics_terms(const Model & model, Data & data, const VectorXd & q, const VectorXd & v,
                    const VectorXd & zero) {
  pinocchio::nonLinearEffects(model, data, q, v);
  pinocchio::crba(model, data, q, pinocchio::Convention::WORLD);
  pinocchio::forwardKinematics(model, data, q, v, zero);  // (after crba: data.a is the bias acceleration)
  pinocchio::computeJointJacobians(model, data);
  pinocchio::updateFramePlacements(model, data);
}

// LU with partial pivoting (LAPACK dgesv's algorithm) and |det| from its diagonal
struct LUSolve {
  Eigen::PartialPivLU<MatrixXd> lu;
  double abs_det;
  explicit LUSolve(const MatrixXd & A) : lu(A) {
    abs_det = std::abs(lu.matrixLU().diagonal().prod());
  }
  // _linalg.solve: LAPACK's info (the first exactly zero pivot, 1-based) raises as a singular matrix
  void require_regular() const {
    const auto d = lu.matrixLU().diagonal();
    for (Eigen::Index i = 0; i < d.size(); ++i)
      if (d(i) == 0.0) throw NumericalFailure("singular matrix (LAPACK dgesv info = " + std::to_string(i + 1) + ")");
  }
};

// --- the plant (Plant._terms / _qdd / solve of micbench/plant/model.py) --------------------

struct GraspTerm {
  int kind;  // 0 pivot, 1 rigid, 2 rcc (end-effector frame), 3 rcc_inertial
  int fe, fg;
  Vec2 K, B, rest;   // rcc: stiffness, damping; rest offset d0 (inertial) or centre (end-effector frame)
  double rest_angle; // rigid: the relative angle to hold
};

struct WallTerm {
  Vec2 point, normal;
  double k, b;
  std::vector<int> frames;
};

struct Terms {
  VectorXd tau_ext;
  MatrixXd Jc;
  VectorXd gamma;
  std::vector<VectorXd> grasp_forces;
  Vec3 contact;
  MatrixXd contact_points;  // (n_contacts, 2)
  double constraint_error;
};

double frame_angle(const Eigen::Matrix3d & R) { return std::atan2(R(1, 0), R(0, 0)); }

// the mass matrix from the upper triangle crba fills (plant/model.py's symmetric_mass_matrix)
MatrixXd symmetric_mass_matrix(const Data & data) {
  MatrixXd H = data.M;
  H.triangularView<Eigen::StrictlyLower>() = H.transpose();
  return H;
}

// a frame's planar task terms (RobotModel.ee_terms, and the simulator's log): its pose (x, y, phi), the
// TASK_ROWS of its LOCAL_WORLD_ALIGNED Jacobian (J6: 6 x nv scratch) and of its classical acceleration
void planar_frame_terms(const Model & model, Data & data, int fid, MatrixXd & J6, Vec3 & pose,
                        MatrixXd & J, Vec3 & bias) {
  const auto & M = data.oMf[fid];
  pose = Vec3(M.translation()(0), M.translation()(1), frame_angle(M.rotation()));
  J6.setZero();
  pinocchio::getFrameJacobian(model, data, fid, LWA, J6);
  const auto acc = pinocchio::getFrameClassicalAcceleration(model, data, fid, LWA).toVector();
  J.resize(3, model.nv);
  for (int r = 0; r < 3; ++r) {
    J.row(r) = J6.row(TASK_ROWS[r]);
    bias(r) = acc(TASK_ROWS[r]);
  }
}

struct Plant {
  Model model;
  Data data;
  int nq, nu, n_lambda, n_contacts;
  double bg_d, bg_p;
  std::vector<GraspTerm> grasps;
  std::vector<WallTerm> walls;
  VectorXd tau_external, limit;
  std::vector<int> actuated, robot, object;  // object: the first segment's pose coordinates (x, y, theta)
  // a flexible object: each segment's pose coordinates and mass, the bushings, how its pose is measured
  std::vector<std::array<int, 3>> segments;
  std::vector<double> segment_mass;
  struct Bushing { int fa, fb; std::array<int, 3> ia, ib; Vec3 K, B; };
  std::vector<Bushing> bushings;
  int measure_segment = -1;   // measured_pose "segment": that segment's index; -1 otherwise
  int line_fa = -1, line_fb = -1;  // the grasp line's end frames (the composite angle)
  double line_angle0 = 0.0;
  std::vector<std::array<int, 3>> lambda_rows;  // (grasp, first row, end row)
  MatrixXd J6a, J6b, Jw, dJ;  // scratch, sized once
  VectorXd tau, zero;
  double time_kinematics = 0.0, time_kkt = 0.0;  // profile: dynamics_terms; the KKT solves

  explicit Plant(const py::dict & spec) : model(build_model(spec["model"].cast<py::dict>())), data(model) {
    nq = model.nv;
    actuated = get<std::vector<int>>(spec, "actuated");
    robot = get<std::vector<int>>(spec, "robot");
    object = get<std::vector<int>>(spec, "object");
    nu = static_cast<int>(actuated.size());
    bg_d = get<double>(spec, "baumgarte_d");
    bg_p = get<double>(spec, "baumgarte_p");
    tau_external = get<VectorXd>(spec, "tau_external");
    limit = get<VectorXd>(spec, "command_limit");
    int row = 0;
    for (auto item : spec["grasps"].cast<py::list>()) {
      auto g = item.cast<py::dict>();
      GraspTerm t;
      std::string kind = get<std::string>(g, "kind");
      t.kind = kind == "pivot" ? 0 : kind == "rigid" ? 1 : kind == "rcc" ? 2 : kind == "rcc_inertial" ? 3 : -1;
      if (t.kind < 0) throw std::invalid_argument("micbench engine: unsupported grasp " + kind);
      t.fe = get<int>(g, "ee_frame");
      t.fg = get<int>(g, "grasp_frame");
      t.K = get<Vec2>(g, "K");
      t.B = get<Vec2>(g, "B");
      t.rest = get<Vec2>(g, "rest");
      t.rest_angle = get<double>(g, "rest_angle");
      if (t.kind <= 1) {
        int k = t.kind == 0 ? 2 : 3;
        lambda_rows.push_back({static_cast<int>(grasps.size()), row, row + k});
        row += k;
      }
      grasps.push_back(t);
    }
    n_lambda = row;
    for (auto item : spec["segments"].cast<py::list>()) {
      auto idx = item.cast<std::vector<int>>();
      segments.push_back({idx[0], idx[1], idx[2]});
    }
    segment_mass = get<std::vector<double>>(spec, "segment_mass");
    for (auto item : spec["bushings"].cast<py::list>()) {
      auto b = item.cast<py::dict>();
      auto ia = get<std::vector<int>>(b, "ia"), ib = get<std::vector<int>>(b, "ib");
      bushings.push_back({get<int>(b, "fa"), get<int>(b, "fb"), {ia[0], ia[1], ia[2]}, {ib[0], ib[1], ib[2]},
                          get<Vec3>(b, "K"), get<Vec3>(b, "B")});
    }
    measure_segment = get<int>(spec, "measure_segment");
    line_fa = get<int>(spec, "line_fa");
    line_fb = get<int>(spec, "line_fb");
    line_angle0 = get<double>(spec, "line_angle0");
    n_contacts = 0;
    for (auto item : spec["walls"].cast<py::list>()) {
      auto w = item.cast<py::dict>();
      WallTerm t;
      t.point = get<Vec2>(w, "point");
      t.normal = get<Vec2>(w, "normal");
      t.k = get<double>(w, "stiffness");
      t.b = get<double>(w, "damping");
      t.frames = get<std::vector<int>>(w, "frames");
      n_contacts += static_cast<int>(t.frames.size());
      walls.push_back(t);
    }
    J6a = MatrixXd::Zero(6, nq);
    J6b = MatrixXd::Zero(6, nq);
    Jw = MatrixXd::Zero(6, nq);
    dJ = MatrixXd::Zero(6, nq);
    tau = VectorXd::Zero(nq);
    zero = VectorXd::Zero(nq);
  }

  void frame_jacobian(int fid, MatrixXd & J) {
    J.setZero();
    pinocchio::getFrameJacobian(model, data, fid, LWA, J);
  }

  // every torque-independent term at (q, v); ``full`` adds the sensors' extras
  void terms(const VectorXd & q, const VectorXd & v, bool full, Terms & out) {
    const auto tick = std::chrono::steady_clock::now();
    dynamics_terms(model, data, q, v, zero);
    time_kinematics += seconds_since(tick);
    out.tau_ext = tau_external;
    out.Jc.resize(n_lambda, nq);
    out.gamma.resize(n_lambda);
    if (full) out.grasp_forces.assign(grasps.size(), VectorXd());  // (the integrator's stages need none)
    double err2 = 0.0;
    int row = 0;
    for (std::size_t i = 0; i < grasps.size(); ++i) {
      const GraspTerm & g = grasps[i];
      frame_jacobian(g.fe, J6a);
      frame_jacobian(g.fg, J6b);
      const auto & Me = data.oMf[g.fe];
      const auto & Mg = data.oMf[g.fg];
      if (g.kind == 2) {  // RCC on the wrist: its compliance centre is fixed in the end-effector frame
        Vec2 pe = Me.translation().head<2>(), pg = Mg.translation().head<2>();
        Vec2 arm = Me.rotation().topLeftCorner<2, 2>() * g.rest;
        Vec2 pc = pe + arm;
        MatrixXd J_centre = J6a.topRows(2);
        J_centre.row(0) += -arm(1) * J6a.row(5);
        J_centre.row(1) += arm(0) * J6a.row(5);
        Vec2 f = g.K.cwiseProduct(pc - pg) + g.B.cwiseProduct((J_centre - J6b.topRows(2)) * v);
        Vec2 r = pg - pe;
        MatrixXd Jf = J6b.topRows(2) - J6a.topRows(2);
        Jf.row(0) -= -r(1) * J6a.row(5);
        Jf.row(1) -= r(0) * J6a.row(5);
        out.tau_ext.noalias() += Jf.transpose() * f;
        if (full) out.grasp_forces[i] = f;
        continue;
      }
      dJ = J6a - J6b;
      double g0 = Me.translation()(0) - Mg.translation()(0);
      double g1 = Me.translation()(1) - Mg.translation()(1);
      const Eigen::Matrix<double, 6, 1> dv = dJ * v;
      if (g.kind == 3) {  // the spec's RCC: f = K (p_E - p_g - d0) + B (v_E - v_g), d0 inertial
        Vec2 f(g.K(0) * (g0 - g.rest(0)) + g.B(0) * dv(0), g.K(1) * (g1 - g.rest(1)) + g.B(1) * dv(1));
        out.tau_ext.noalias() -= dJ.topRows(2).transpose() * f;
        if (full) out.grasp_forces[i] = f;
        continue;
      }
      pinocchio::Motion drift = pinocchio::getFrameClassicalAcceleration(model, data, g.fe, LWA)
                                - pinocchio::getFrameClassicalAcceleration(model, data, g.fg, LWA);
      const auto a = drift.toVector();
      if (full) err2 += g0 * g0 + g1 * g1;
      out.Jc.row(row) = dJ.row(0);
      out.Jc.row(row + 1) = dJ.row(1);
      out.gamma(row) = a(0) + bg_d * dv(0) + bg_p * g0;
      out.gamma(row + 1) = a(1) + bg_d * dv(1) + bg_p * g1;
      row += 2;
      if (g.kind == 1) {
        double ang_err = wrap_angle(frame_angle(Me.rotation()) - frame_angle(Mg.rotation()) - g.rest_angle);
        if (full) err2 += ang_err * ang_err;
        out.Jc.row(row) = dJ.row(5);
        out.gamma(row) = a(5) + bg_d * dv(5) + bg_p * ang_err;
        row += 1;
      }
    }
    if (full) {
      out.contact.setZero();
      out.contact_points.resize(n_contacts, 2);
    }
    int c = 0;
    for (const WallTerm & w : walls) {
      for (int fid : w.frames) {
        Vec2 p = data.oMf[fid].translation().head<2>();
        if (full) out.contact_points.row(c) = p.transpose();
        double depth = (w.point - p).dot(w.normal);
        if (depth > 0.0) {
          frame_jacobian(fid, Jw);
          double fn = std::max(w.k * depth - w.b * (Jw.topRows(2) * v).dot(w.normal), 0.0);  // unilateral
          if (fn > 0.0) {
            Vec2 f = fn * w.normal;
            out.tau_ext.noalias() += Jw.topRows(2).transpose() * f;
            if (full) {
              Vec2 r = p - composite_cm(q);
              out.contact += Vec3(f(0), f(1), r(0) * f(1) - r(1) * f(0));
            }
          }
        }
        ++c;
      }
    }
    for (const Bushing & b : bushings) {  // Plant._terms: the exact gradient of the bushing's energy
      frame_jacobian(b.fa, J6a);
      frame_jacobian(b.fb, J6b);
      const Eigen::Matrix2d Ra = data.oMf[b.fa].rotation().topLeftCorner<2, 2>();
      const Vec2 d = Ra.transpose() * (data.oMf[b.fb].translation().head<2>() - data.oMf[b.fa].translation().head<2>());
      const Vec2 dd = Ra.transpose() * ((J6b.topRows(2) - J6a.topRows(2)) * v);
      const Vec2 f = Ra * (b.K.head<2>().cwiseProduct(d) + b.B.head<2>().cwiseProduct(dd));
      out.tau_ext.noalias() += (J6a.topRows(2) - J6b.topRows(2)).transpose() * f;
      const double bend = b.K(2) * (q(b.ib[2]) - q(b.ia[2])) + b.B(2) * (v(b.ib[2]) - v(b.ia[2]));
      out.tau_ext(b.ib[2]) -= bend;
      out.tau_ext(b.ia[2]) += bend + d(0) * d(1) * (b.K(1) - b.K(0));
    }
    out.constraint_error = std::sqrt(err2);
  }

  // Plant._composite_cm: the object's CM (the first segment's origin for a rigid object)
  Vec2 composite_cm(const VectorXd & q) const {
    if (segments.size() == 1) return Vec2(q(segments[0][0]), q(segments[0][1]));
    Vec2 sum = Vec2::Zero();
    double total = 0.0;
    for (std::size_t k = 0; k < segments.size(); ++k) {
      sum += segment_mass[k] * Vec2(q(segments[k][0]), q(segments[k][1]));
      total += segment_mass[k];
    }
    return sum / total;
  }

  // Plant.object_pose: the measured pose, rate and acceleration (after terms() at (q, v); qdd may be null)
  void object_pose(const VectorXd & q, const VectorXd & v, const VectorXd * qdd, Vec3 & x, Vec3 & xd, Vec3 & xdd) {
    if (segments.size() == 1 || measure_segment >= 0) {
      const auto & idx = segments[segments.size() == 1 ? 0 : measure_segment];
      for (int i = 0; i < 3; ++i) {
        x(i) = q(idx[i]);
        xd(i) = v(idx[i]);
        if (qdd) xdd(i) = (*qdd)(idx[i]);
      }
      return;
    }
    double total = 0.0;
    for (double mk : segment_mass) total += mk;
    Vec2 c = Vec2::Zero(), cd = Vec2::Zero(), cdd = Vec2::Zero();
    for (std::size_t k = 0; k < segments.size(); ++k) {
      const double mk = segment_mass[k] / total;
      c += mk * Vec2(q(segments[k][0]), q(segments[k][1]));
      cd += mk * Vec2(v(segments[k][0]), v(segments[k][1]));
      if (qdd) cdd += mk * Vec2((*qdd)(segments[k][0]), (*qdd)(segments[k][1]));
    }
    const Vec2 d = data.oMf[line_fb].translation().head<2>() - data.oMf[line_fa].translation().head<2>();
    frame_jacobian(line_fb, J6b);
    frame_jacobian(line_fa, J6a);
    const MatrixXd J = (J6b - J6a).topRows(2);
    const Vec2 dd = J * v;
    const double n2 = d.dot(d);
    const double cross = d(0) * dd(1) - d(1) * dd(0);
    const double theta0 = q(segments[0][2]);
    x = Vec3(c(0), c(1), theta0 + wrap_angle(std::atan2(d(1), d(0)) - line_angle0 - theta0));
    xd = Vec3(cd(0), cd(1), cross / n2);
    if (qdd) {
      const Vec2 bias = pinocchio::getFrameClassicalAcceleration(model, data, line_fb, LWA).linear().head<2>()
                        - pinocchio::getFrameClassicalAcceleration(model, data, line_fa, LWA).linear().head<2>();
      const Vec2 ddd = J * (*qdd) + bias;
      const double thdd = (d(0) * ddd(1) - d(1) * ddd(0)) / n2 - 2.0 * d.dot(dd) * cross / (n2 * n2);
      xdd = Vec3(cdd(0), cdd(1), thdd);
    }
  }

  // generalised accelerations under command u (the exact grasps' multipliers in data.lambda_c)
  VectorXd qdd(const Terms & t, const VectorXd & u) {
    tau = t.tau_ext;
    for (int i = 0; i < nu; ++i) tau(actuated[i]) += u(i);
    if (n_lambda) {
      const auto tick = std::chrono::steady_clock::now();
      VectorXd out = pinocchio::forwardDynamics(model, data, tau, t.Jc, t.gamma, 0.0);
      time_kkt += seconds_since(tick);
      return out;
    }
    return symmetric_mass_matrix(data).partialPivLu().solve(tau - data.nle);
  }

  std::vector<VectorXd> solved_grasp_forces(const Terms & t) {
    std::vector<VectorXd> forces = t.grasp_forces;
    for (const auto & r : lambda_rows) forces[r[0]] = -data.lambda_c.segment(r[1], r[2] - r[1]);
    return forces;
  }

  VectorXd acceleration(const VectorXd & q, const VectorXd & v, const VectorXd & u, Terms & scratch) {
    terms(q, v, false, scratch);
    return qdd(scratch, u);
  }

  VectorXd clip(const VectorXd & u) const { return u.cwiseMax(-limit).cwiseMin(limit); }
};

// --- the controllers' robot model (RobotModel of model.py) ---------------------------------

struct RobotModel {
  Model model;
  Data data;
  int n;
  std::vector<int> ee_frames;
  MatrixXd J6, J3;
  VectorXd zero;

  explicit RobotModel(const py::dict & spec)
      : model(build_model(spec["model"].cast<py::dict>())), data(model), n(model.nv),
        ee_frames(get<std::vector<int>>(spec, "ee_frames")), J6(MatrixXd::Zero(6, model.nv)), zero(VectorXd::Zero(model.nv)) {}

  void update(const VectorXd & q, const VectorXd & v) { dynamics_terms(model, data, q, v, zero); }

  MatrixXd H() const { return symmetric_mass_matrix(data); }

  // poses (n_arms, 3), J (3 n_arms, n), bias (3 n_arms)
  void ee_terms(MatrixXd & poses, MatrixXd & J, VectorXd & bias) {
    const int na = static_cast<int>(ee_frames.size());
    poses.resize(na, 3);
    J.resize(3 * na, n);
    bias.resize(3 * na);
    Vec3 pose, b;
    for (int a = 0; a < na; ++a) {
      planar_frame_terms(model, data, ee_frames[a], J6, pose, J3, b);
      poses.row(a) = pose.transpose();
      J.middleRows(3 * a, 3) = J3;
      bias.segment<3>(3 * a) = b;
    }
  }
};

// --- estimators (controllers/estimators.py) --------------------------------------------------

struct Estimator {
  int type;  // 0 finite difference, 1 low-pass, 2 exact
  bool second_difference;
  int m, history;
  double dt, alpha;
  int ring_size() const { return type == 2 ? 0 : 3 * history; }

  // Fc_hat and the new state (ring newest first, then the filter's output for the low-pass)
  Vec3 estimate(VectorXd & state, const Vec3 & x, const Vec3 & xd, const Eigen::Matrix3d & M, const Vec3 & F_omega,
                const Vec3 & F_o, const Vec3 & G_Fe, const Vec3 & true_force) const {
    if (type == 2) return true_force;
    const int n = ring_size();
    Vec3 xdd;
    if (second_difference)
      xdd = (x - 2.0 * state.segment<3>(3 * (m - 1)) + state.segment<3>(3 * (2 * m - 1))) / (dt * dt);
    else
      xdd = (xd - state.segment<3>(3 * (m - 1))) / dt;
    Vec3 raw = M * xdd + F_omega - F_o - G_Fe;
    VectorXd ring(n);
    ring.head<3>() = second_difference ? x : xd;
    ring.tail(n - 3) = state.head(n - 3);
    state.head(n) = ring;
    if (type == 0) return raw;
    Vec3 y_prev = state.segment<3>(n);
    Vec3 y = y_prev + alpha * (raw - y_prev);
    state.segment<3>(n) = y;
    return y;
  }
};

// --- the built-in controllers (controllers/base.py, mic.py, oic.py, ic.py) -------------------

struct Controller {
  std::string name;
  int kind;  // 0 mic, 1 oic, 2 ic
  RobotModel robot;
  Estimator est;
  bool floating, base_actuated;
  int n_base_rows, n_base;  // rows of x~ for the base; the base's coordinates in the robot's q
  std::vector<int> ee_index, ufc_index, angle_rows, grasp_kind;  // grasp_kind: 1 rigid, 0 force only
  Vec3 M_d, K_d, K_p, F_o;
  VectorXd md_t, kd_t, kp_t, W, F_int;
  bool has_F_int;
  Eigen::Matrix3d M_obj;
  MatrixXd grasp_points;  // (n_arms, 2)
  Vec3 base_hold;

  Controller(const py::dict & spec)
      : name(get<std::string>(spec, "name")), robot(spec["robot"].cast<py::dict>()) {
    std::string k = get<std::string>(spec, "kind");
    kind = k == "mic" ? 0 : k == "oic" ? 1 : k == "ic" ? 2 : -1;
    if (kind < 0) throw std::invalid_argument("micbench engine: unsupported controller " + k);
    auto e = spec["estimator"].cast<py::dict>();
    std::string et = get<std::string>(e, "type");
    est.type = et == "finite_difference" ? 0 : et == "low_pass" ? 1 : et == "exact" ? 2 : -1;
    if (est.type < 0) throw std::invalid_argument("micbench engine: unsupported estimator " + et);
    est.second_difference = get<std::string>(e, "formula") == "second_difference";
    est.m = get<int>(e, "m");
    est.history = est.second_difference ? 2 * est.m : est.m;
    est.dt = get<double>(e, "dt");
    est.alpha = get<double>(e, "alpha");
    floating = get<bool>(spec, "floating");
    base_actuated = get<bool>(spec, "base_actuated");
    n_base_rows = get<int>(spec, "n_base_rows");
    n_base = get<int>(spec, "n_base");
    ee_index = get<std::vector<int>>(spec, "ee_index");
    ufc_index = get<std::vector<int>>(spec, "ufc_index");
    angle_rows = get<std::vector<int>>(spec, "angle_rows");
    grasp_kind = get<std::vector<int>>(spec, "grasp_rigid");
    M_d = get<Vec3>(spec, "M_d");
    K_d = get<Vec3>(spec, "K_d");
    K_p = get<Vec3>(spec, "K_p");
    F_o = get<Vec3>(spec, "F_o");
    md_t = get<VectorXd>(spec, "md_t");
    kd_t = get<VectorXd>(spec, "kd_t");
    kp_t = get<VectorXd>(spec, "kp_t");
    W = get<VectorXd>(spec, "W");
    F_int = get<VectorXd>(spec, "F_int");
    has_F_int = get<bool>(spec, "has_F_int");
    M_obj = get<Eigen::Matrix3d>(spec, "M_object");
    grasp_points = get<MatrixXd>(spec, "grasp_points");
    base_hold = get<Vec3>(spec, "base_hold");
  }

  // Eq. 7's grasp matrix G(theta), shape (3, sum k_i)
  MatrixXd grasp_matrix(double theta) const {
    const double c = std::cos(theta), s = std::sin(theta);
    int k = 0;
    for (int r : grasp_kind) k += r ? 3 : 2;
    MatrixXd G = MatrixXd::Zero(3, k);
    int col = 0;
    for (int a = 0; a < grasp_points.rows(); ++a) {
      double x0 = grasp_points(a, 0), y0 = grasp_points(a, 1);
      double rx = c * x0 - s * y0, ry = s * x0 + c * y0;
      G(0, col) = 1.0; G(1, col + 1) = 1.0;
      G(2, col) = -ry; G(2, col + 1) = rx;
      if (grasp_kind[a]) { G(2, col + 2) = 1.0; col += 3; } else { col += 2; }
    }
    return G;
  }

  // J_C^-1 rhs with the Hadamard-ratio singularity test of Controller.solve_task
  VectorXd solve_task(double t, const MatrixXd & J, const VectorXd & rhs) const {
    LUSolve s(J);
    double norms = J.rowwise().norm().prod();
    if (!(s.abs_det >= 1e-6 * norms))
      throw NumericalFailure(name + ": J_C is singular at t = " + fmt3(t) + " s (an arm is at a kinematic singularity)");
    return s.lu.solve(rhs);
  }

  VectorXd command(double t, const MatrixXd & H, const VectorXd & C, const MatrixXd & J, const VectorXd & Jdv,
                   const VectorXd & a_task, const VectorXd & wrench) const {
    if (!floating) {
      VectorXd Q = H * solve_task(t, J, a_task - Jdv) + C + J.transpose() * wrench;
      if (base_actuated || n_base == 0) return Q;
      return Q.tail(Q.size() - n_base);
    }
    // free_floating_command: the generalised-Jacobian law on an unactuated base
    const int n = static_cast<int>(H.rows()), nb = 3, nj = n - 3;
    MatrixXd rhs_b(nb, nj + 1 + J.rows());
    rhs_b << H.block(0, nb, nb, nj), C.head(nb), J.leftCols(nb).transpose();
    LUSolve hb(H.topLeftCorner(nb, nb));
    hb.require_regular();
    MatrixXd Hb_inv_Hbm = hb.lu.solve(rhs_b);
    MatrixXd Hbm_part = Hb_inv_Hbm.leftCols(nj);
    VectorXd Cb_part = Hb_inv_Hbm.col(nj);
    MatrixXd Jb_part = Hb_inv_Hbm.rightCols(J.rows());
    MatrixXd H_star = H.bottomRightCorner(nj, nj) - H.block(nb, 0, nj, nb) * Hbm_part;
    VectorXd C_star = C.tail(nj) - H.block(nb, 0, nj, nb) * Cb_part;
    MatrixXd J_b = J.leftCols(nb);
    MatrixXd J_star = J.rightCols(nj) - J_b * Hbm_part;
    VectorXd base_bias = J_b * (Cb_part + Jb_part * wrench);
    VectorXd qdd_m = solve_task(t, J_star, a_task - Jdv + base_bias);
    return H_star * qdd_m + C_star + J_star.transpose() * wrench;
  }

  // one sample: the command (before limits) and the contact-force estimate; ``state`` in place
  VectorXd step(double t, const VectorXd & q, const VectorXd & v, const Vec3 & x, const Vec3 & xd,
                const std::vector<VectorXd> & grasp_forces, const Vec3 & true_force, VectorXd & state,
                const Vec3 & x_des, const Vec3 & xd_des, const Vec3 & xdd_des, const VectorXd & xt_des, const VectorXd & vt_des,
                const VectorXd & at_des, Vec3 & Fc_hat) {
    int k_total = 0;
    for (const auto & f : grasp_forces) k_total += static_cast<int>(f.size());
    VectorXd Fe(k_total);
    int off = 0;
    for (const auto & f : grasp_forces) { Fe.segment(off, f.size()) = f; off += static_cast<int>(f.size()); }

    Vec3 a_cmd = Vec3::Zero();
    VectorXd F_e_req;
    if (kind != 2) {  // object level, Eq. 11-15
      Vec3 e = x_des - x, ed = xd_des - xd;
      MatrixXd G = grasp_matrix(x(2));
      Vec3 G_Fe = G * Fe;
      Fc_hat = est.estimate(state, x, xd, M_obj, Vec3::Zero(), F_o, G_Fe, true_force);
      a_cmd = xdd_des + (K_d.cwiseProduct(ed) + K_p.cwiseProduct(e) + Fc_hat).cwiseQuotient(M_d);
      MatrixXd GW = G * W.cwiseInverse().asDiagonal();
      MatrixXd A = GW * G.transpose();
      LUSolve s(A);
      s.require_regular();  // weighted_pseudoinverse's solve
      MatrixXd G_pinv = s.lu.solve(GW).transpose();
      F_e_req = G_pinv * (M_obj * a_cmd - (Fc_hat + F_o));
      if (has_F_int) F_e_req = F_e_req + F_int - G_pinv * (G * F_int);
    } else {
      Fc_hat.setConstant(std::numeric_limits<double>::quiet_NaN());
    }

    robot.update(q, v);
    MatrixXd poses, J_all, H = robot.H();
    VectorXd bias_all;
    robot.ee_terms(poses, J_all, bias_all);
    const int n_ee = static_cast<int>(ee_index.size());
    const int n_rows = n_base_rows + n_ee;
    VectorXd x_t(n_rows), Jdv(n_rows);
    MatrixXd J = MatrixXd::Zero(n_rows, robot.n);
    for (int b = 0; b < n_base_rows; ++b) { x_t(b) = q(b); J(b, b) = 1.0; Jdv(b) = 0.0; }
    for (int i = 0; i < n_ee; ++i) {
      int idx = ee_index[i];
      x_t(n_base_rows + i) = poses(idx / 3, idx % 3);
      J.row(n_base_rows + i) = J_all.row(idx);
      Jdv(n_base_rows + i) = bias_all(idx);
    }
    VectorXd a_t(n_rows), wrench = VectorXd::Zero(n_rows);
    if (kind == 0 || kind == 2) {
      VectorXd e_t = xt_des - x_t;
      for (int r : angle_rows) e_t(r) = wrap_angle(e_t(r));
      VectorXd ed_t = vt_des - J * v;
      VectorXd force(n_rows);
      if (kind == 0) {
        for (int r = 0; r < n_rows; ++r) force(r) = Fc_hat(ufc_index[r]);
        wrench.tail(n_ee) = F_e_req;
      } else {  // IC: each end-effector's own interaction force, F_ext = -F_e
        force.setZero();
        force.tail(n_ee) = -Fe;
        wrench = -force;
      }
      a_t = at_des + (kd_t.cwiseProduct(ed_t) + kp_t.cwiseProduct(e_t) + force).cwiseQuotient(md_t);
    } else {  // OIC: the end-effector accelerations the commanded object motion implies
      const double c = std::cos(x(2)), s = std::sin(x(2)), omega = xd(2), alpha = a_cmd(2);
      for (int i = 0; i < n_ee; ++i) {
        int idx = ee_index[i], a = idx / 3, comp = idx % 3;
        double x0 = grasp_points(a, 0), y0 = grasp_points(a, 1);
        double rx = x0 * c + y0 * (-s), ry = x0 * s + y0 * c;  // rows R(theta) r^0 (as r0 @ [[c, s], [-s, c]])
        double rpx = -ry, rpy = rx;                              // z x r
        double a_pt = comp == 0 ? alpha * rpx - (omega * omega) * rx : alpha * rpy - (omega * omega) * ry;
        a_t(n_base_rows + i) = comp == 2 ? a_cmd(2) : a_cmd(comp) + a_pt;
      }
      for (int b = 0; b < n_base_rows; ++b) {
        double base_e = base_hold(b) - x_t(b);
        if (std::find(angle_rows.begin(), angle_rows.end(), b) != angle_rows.end()) base_e = wrap_angle(base_e);  // as task_error
        double base_ed = -(J.row(b) * v)(0);
        a_t(b) = (K_d(b) * base_ed + K_p(b) * base_e) / M_d(b);
      }
      wrench.tail(n_ee) = F_e_req;
    }
    return command(t, H, robot.data.nle, J, Jdv, a_t, wrench);
  }
};

// --- the sensors (micbench/sensors.py SensorModel) -------------------------------------------

struct Measurement {
  VectorXd q, v;
  Vec3 x, xd;
  std::vector<VectorXd> grasp_forces;
  Vec3 true_contact_force;
};

struct Sensors {
  bool ideal;
  int delay;  // samples
  Vec3 pose_bias, pose_noise, rate_noise, wrench_bias;
  double wrench_noise;
  RowMatrixXd normals;  // every standard normal draw of the run, a row per sample (SensorModel.noise_table)
  std::vector<Measurement> ring;  // the last delay + 1 corrupted measurements, by sample index modulo delay + 1
  Measurement first;

  explicit Sensors(const py::dict & spec)
      : ideal(get<bool>(spec, "ideal")), delay(get<int>(spec, "delay")), pose_bias(get<Vec3>(spec, "pose_bias")),
        pose_noise(get<Vec3>(spec, "pose_noise")), rate_noise(get<Vec3>(spec, "rate_noise")),
        wrench_bias(get<Vec3>(spec, "wrench_bias")), wrench_noise(get<double>(spec, "wrench_noise")),
        normals(get<RowMatrixXd>(spec, "normals")), ring(delay + 1) {}

  // SensorModel.corrupt with sample k's draws, then the delay line: what the controller reads at sample k
  const Measurement & read(int k, const Measurement & truth) {
    Measurement & seen = ring[k % (delay + 1)];
    seen = truth;
    const auto draw = normals.row(k);
    seen.x = (truth.x + pose_bias) + pose_noise.cwiseProduct(Vec3(draw(0), draw(1), draw(2)));
    seen.xd = truth.xd + rate_noise.cwiseProduct(Vec3(draw(3), draw(4), draw(5)));
    int c = 6;
    for (std::size_t i = 0; i < truth.grasp_forces.size(); ++i) {
      const auto n = truth.grasp_forces[i].size();
      seen.grasp_forces[i] = (truth.grasp_forces[i] + wrench_bias.head(n)) + wrench_noise * draw.segment(c, n).transpose();
      c += static_cast<int>(n);
    }
    if (k == 0) first = seen;
    return k >= delay ? ring[(k - delay) % (delay + 1)] : first;
  }

  // SensorModel.get_state of the delay line as it stood at the start of sample k (oldest first; empty at k = 0)
  VectorXd delay_line(int k) const {
    std::vector<double> flat;
    for (int j = k - delay; j < k && k > 0; ++j) {
      const Measurement & m = j <= 0 ? first : ring[j % (delay + 1)];
      flat.insert(flat.end(), m.q.data(), m.q.data() + m.q.size());
      flat.insert(flat.end(), m.v.data(), m.v.data() + m.v.size());
      flat.insert(flat.end(), m.x.data(), m.x.data() + 3);
      flat.insert(flat.end(), m.xd.data(), m.xd.data() + 3);
      for (const auto & f : m.grasp_forces) flat.insert(flat.end(), f.data(), f.data() + f.size());
      flat.insert(flat.end(), m.true_contact_force.data(), m.true_contact_force.data() + 3);
    }
    return Eigen::Map<VectorXd>(flat.data(), static_cast<Eigen::Index>(flat.size()));
  }
};

// --- the loop (micbench/sim.py simulate) -----------------------------------------------------

// The controller's part of one sample when the law is Python's (a plug-in, a subclass of a built-in): ``law(k, t, q,
// v, x, xd, grasp_forces, contact_force)`` with what the controller reads (the sensors' corruption and delay applied
// here) returns (status, message, u_cmd, contact_force_estimate); a status other than "ok" ("diverged", "failed")
// stops the run with that message, as the Python loop's guarded_sample does (micbench/sim/loop.py builds ``law``)
struct PythonLaw {
  py::object law;
  std::string status, message;
  // false: the run stops here (status, message)
  bool step(int k, double t, const Measurement & m, VectorXd & u_cmd, Vec3 & Fc_hat) {
    py::gil_scoped_acquire acquire;
    py::list forces;
    for (const auto & f : m.grasp_forces) forces.append(py::cast(f));
    py::tuple r = law(k, t, m.q, m.v, m.x, m.xd, forces, m.true_contact_force);
    status = r[0].cast<std::string>();
    if (status != "ok") {
      message = r[1].cast<std::string>();
      return false;
    }
    u_cmd = r[2].cast<VectorXd>();
    Fc_hat = r[3].cast<Vec3>();
    return true;
  }
};

py::dict run(const py::dict & plant_spec, const py::dict & ctrl_spec, const py::dict & loop, py::object progress) {
  Plant plant(plant_spec);
  const bool python_law = get<std::string>(ctrl_spec, "kind") == "python";
  std::unique_ptr<Controller> builtin;
  PythonLaw law;
  if (python_law) law.law = ctrl_spec["law"];
  else builtin = std::make_unique<Controller>(ctrl_spec);
  const int N = get<int>(loop, "samples");
  const double rate = get<double>(loop, "control_rate");
  const double h = get<double>(loop, "step");
  const int substeps = get<int>(loop, "substeps");
  const std::string method = get<std::string>(loop, "integrator");
  const double divergence_speed = get<double>(loop, "divergence_speed");
  const double divergence_drift = get<double>(loop, "divergence_drift");
  const double control_period = get<double>(loop, "control_period");
  RowMatrixXd tab_x, tab_xd, tab_xdd, tab_pt, tab_vt, tab_at;  // the built-in law's desired motion, tabulated in Python
  if (!python_law) {  // (a Python law computes its own)
    tab_x = get<RowMatrixXd>(loop, "x_des");
    tab_xd = get<RowMatrixXd>(loop, "xd_des");
    tab_xdd = get<RowMatrixXd>(loop, "xdd_des");
    tab_pt = get<RowMatrixXd>(loop, "xt_des");
    tab_vt = get<RowMatrixXd>(loop, "vt_des");
    tab_at = get<RowMatrixXd>(loop, "at_des");
  }
  VectorXd q = get<VectorXd>(loop, "q0"), v = get<VectorXd>(loop, "v0");
  VectorXd state = get<VectorXd>(loop, "controller_state0");
  Sensors sensors(loop["sensors"].cast<py::dict>());
  int k_started = 0;
  const int n = N + 1, nq = plant.nq, nu = plant.nu;
  const std::vector<int> plant_ee = get<std::vector<int>>(plant_spec, "ee_frames");
  const int n_arms = static_cast<int>(plant_ee.size());
  const int nr = static_cast<int>(plant.robot.size());

  RowMatrixXd rec_q(n, nq), rec_v(n, nq), rec_qdd(n, nq), rec_u(n, nu), rec_ucmd(n, nu), rec_fc(n, 3), rec_est(n, 3),
      rec_drift(n, 1), rec_eep(n, 3 * n_arms), rec_eev(n, 3 * n_arms), rec_eea(n, 3 * n_arms), rec_fe(n, 2 * n_arms),
      rec_cp(n, 2 * plant.n_contacts), rec_obj(n, 9);
  VectorXd u_held = VectorXd::Zero(nu), state_in = state;
  std::string status = "ok", message;
  int k_done = -1;
  Terms prepared, scratch;
  MatrixXd J6 = MatrixXd::Zero(6, nq), J3;
  Vec3 ee_pose, ee_bias;
  double time_plant = 0.0, time_controller = 0.0, time_record = 0.0;
  const auto loop_start = std::chrono::steady_clock::now();
  {
    py::gil_scoped_release release;
    for (int k = 0; k < n; ++k) {
      const double t = k / rate;
      state_in = state;
      k_started = k;
      // -- one sample (control_sample): sense under the held command, compute, clip
      auto tick = std::chrono::steady_clock::now();
      plant.terms(q, v, true, prepared);
      VectorXd qdd_sensed = plant.qdd(prepared, u_held);
      std::vector<VectorXd> sensed_forces = plant.solved_grasp_forces(prepared);
      Vec3 x_obj, xd_obj, xdd_unused;
      plant.object_pose(q, v, nullptr, x_obj, xd_obj, xdd_unused);
      VectorXd q_r(nr), v_r(nr);
      for (int i = 0; i < nr; ++i) { q_r(i) = q(plant.robot[i]); v_r(i) = v(plant.robot[i]); }
      Measurement truth{q_r, v_r, x_obj, xd_obj, sensed_forces, prepared.contact};
      const Measurement & m = sensors.ideal ? truth : sensors.read(k, truth);
      Vec3 Fc_hat;
      VectorXd u_cmd;
      time_plant += seconds_since(tick);
      tick = std::chrono::steady_clock::now();
      if (python_law) {
        if (!law.step(k, t, m, u_cmd, Fc_hat)) {
          status = law.status;
          message = law.message;
          break;
        }
      } else {
        try {
          u_cmd = builtin->step(t, m.q, m.v, m.x, m.xd, m.grasp_forces, m.true_contact_force, state,
                                tab_x.row(k).transpose(), tab_xd.row(k).transpose(), tab_xdd.row(k).transpose(),
                                tab_pt.row(k).transpose(), tab_vt.row(k).transpose(), tab_at.row(k).transpose(), Fc_hat);
          if (!u_cmd.allFinite())
            throw NumericalFailure(builtin->name + " returned a non-finite command (a singular matrix in its model?)");
        } catch (const NumericalFailure & exc) {
          status = "diverged";
          message = "diverged at t = " + fmt3(t) + " s: " + exc.what();
          break;
        }
      }
      time_controller += seconds_since(tick);
      tick = std::chrono::steady_clock::now();
      VectorXd u = plant.clip(u_cmd);
      VectorXd qdd = plant.qdd(prepared, u);  // just after the new command (RK's first stage)
      time_plant += seconds_since(tick);
      tick = std::chrono::steady_clock::now();

      // -- log: the plant's truth at t_k
      rec_q.row(k) = q.transpose();
      {
        Vec3 x_rec, xd_rec, xdd_rec;
        plant.object_pose(q, v, &qdd, x_rec, xd_rec, xdd_rec);
        rec_obj.row(k) << x_rec.transpose(), xd_rec.transpose(), xdd_rec.transpose();
      }
      rec_v.row(k) = v.transpose();
      rec_qdd.row(k) = qdd.transpose();
      rec_u.row(k) = u.transpose();
      rec_ucmd.row(k) = u_cmd.transpose();
      rec_fc.row(k) = prepared.contact.transpose();
      rec_est.row(k) = Fc_hat.transpose();
      rec_drift(k, 0) = prepared.constraint_error;
      for (int a = 0; a < n_arms; ++a) {
        planar_frame_terms(plant.model, plant.data, plant_ee[a], J6, ee_pose, J3, ee_bias);
        rec_eep.block<1, 3>(k, 3 * a) = ee_pose.transpose();
        rec_eev.block<1, 3>(k, 3 * a) = (J3 * v).transpose();
        rec_eea.block<1, 3>(k, 3 * a) = (J3 * qdd + ee_bias).transpose();
        rec_fe(k, 2 * a) = sensed_forces[a](0);
        rec_fe(k, 2 * a + 1) = sensed_forces[a](1);
      }
      for (int c = 0; c < plant.n_contacts; ++c) {
        rec_cp(k, 2 * c) = prepared.contact_points(c, 0);
        rec_cp(k, 2 * c + 1) = prepared.contact_points(c, 1);
      }
      k_done = k;
      time_record += seconds_since(tick);
      if (k % 100 == 0 && !progress.is_none()) {
        py::gil_scoped_acquire acquire;
        progress(k, n);
      }
      if (k % 100 == 0) {
        py::gil_scoped_acquire acquire;
        if (PyErr_CheckSignals() != 0) throw py::error_already_set();
      }
      if (k == N) break;

      // -- integrate to the next sample under the held command (integrate_sample, _rk_step)
      tick = std::chrono::steady_clock::now();
      VectorXd k1 = qdd;
      for (int s = 0; s < substeps; ++s) {
        if (s) k1 = plant.acceleration(q, v, u, scratch);
        if (method == "euler") {
          VectorXd v1 = v + h * k1;
          q = q + h * v1;
          v = v1;
        } else if (method == "rk2") {
          VectorXd qm = q + 0.5 * h * v, vm = v + 0.5 * h * k1;
          VectorXd am = plant.acceleration(qm, vm, u, scratch);
          q = q + h * vm;
          v = v + h * am;
        } else {
          const double hh = 0.5 * h;
          VectorXd v2 = v + hh * k1;
          VectorXd a2 = plant.acceleration(q + hh * v, v2, u, scratch);
          VectorXd v3 = v + hh * a2;
          VectorXd a3 = plant.acceleration(q + hh * v2, v3, u, scratch);
          VectorXd v4 = v + h * a3;
          VectorXd a4 = plant.acceleration(q + h * v3, v4, u, scratch);
          VectorXd q_new = q + (h / 6.0) * (v + 2.0 * (v2 + v3) + v4);
          VectorXd v_new = v + (h / 6.0) * (k1 + 2.0 * (a2 + a3) + a4);
          q = q_new;
          v = v_new;
        }
      }
      time_plant += seconds_since(tick);
      // -- divergence (sim.divergence)
      if (!(q.allFinite() && v.allFinite()) || v.cwiseAbs().maxCoeff() > divergence_speed) {
        status = "diverged";
        message = "diverged at t = " + fmt3((k + 1) * control_period) + " s (a rate exceeded " + fmtg(divergence_speed) +
                  " or became non-finite)";
        break;
      }
      if (prepared.constraint_error > divergence_drift) {
        char buf[64];
        std::snprintf(buf, sizeof buf, "%.3g", prepared.constraint_error);
        status = "diverged";
        message = "diverged at t = " + fmt3(k * control_period) + " s (the exact grasps drifted " + buf +
                  " m, beyond divergence_drift = " + fmtg(divergence_drift) + " m)";
        break;
      }
      u_held = u;
    }
  }
  const double time_loop = seconds_since(loop_start);
  const int m = k_done + 1;
  py::dict out;
  py::dict timing;
  timing["plant"] = time_plant;
  timing["plant_kinematics"] = plant.time_kinematics;
  timing["plant_kkt"] = plant.time_kkt;
  timing["controller"] = time_controller;
  timing["record"] = time_record;
  timing["loop"] = time_loop;
  out["timing"] = timing;
  out["status"] = status;
  out["message"] = message;
  out["k_done"] = k_done;
  const std::pair<const char *, RowMatrixXd *> records[] = {
      {"q", &rec_q}, {"v", &rec_v}, {"qdd", &rec_qdd}, {"u", &rec_u}, {"u_cmd", &rec_ucmd}, {"contact_force", &rec_fc},
      {"contact_force_estimate", &rec_est}, {"constraint_drift", &rec_drift}, {"ee_pose", &rec_eep},
      {"ee_velocity", &rec_eev}, {"ee_acceleration", &rec_eea}, {"grasp_force", &rec_fe}, {"contact_points", &rec_cp},
      {"object", &rec_obj}};
  for (const auto & rec : records) out[rec.first] = RowMatrixXd(rec.second->topRows(m));
  out["final_q"] = q;
  out["final_v"] = v;
  out["controller_state"] = state_in;
  if (!sensors.ideal && sensors.delay > 0 && k_done > 0) out["sensor_state"] = sensors.delay_line(k_started);
  out["u_held"] = u_held;
  return out;
}

// The engine's own model, rebuilt from ``spec`` (Plant.engine_spec's "model"), evaluated at (q, v) as the loop
// evaluates it (dynamics_terms): M, the nonlinear terms and every frame's placement, LOCAL_WORLD_ALIGNED Jacobian
// and classical acceleration. For tests/test_engine.py, which holds it to the Python model it is rebuilt from.
py::dict model_terms(const py::dict & spec, const VectorXd & q, const VectorXd & v) {
  Model model = build_model(spec);
  Data data(model);
  if (q.size() != model.nq || v.size() != model.nv) throw std::invalid_argument("model_terms: q or v of the wrong size");
  const VectorXd zero = VectorXd::Zero(model.nv);
  dynamics_terms(model, data, q, v, zero);
  py::list placements, jacobians, accelerations;
  MatrixXd J(6, model.nv);
  for (std::size_t f = 0; f < model.frames.size(); ++f) {
    const auto fid = static_cast<pinocchio::FrameIndex>(f);
    placements.append(Eigen::Matrix4d(data.oMf[fid].toHomogeneousMatrix()));
    J.setZero();
    pinocchio::getFrameJacobian(model, data, fid, LWA, J);
    jacobians.append(MatrixXd(J));
    accelerations.append(Eigen::Matrix<double, 6, 1>(pinocchio::getFrameClassicalAcceleration(model, data, fid, LWA).toVector()));
  }
  py::dict out;
  out["M"] = symmetric_mass_matrix(data);
  out["nle"] = VectorXd(data.nle);
  out["placements"] = placements;
  out["jacobians"] = jacobians;
  out["accelerations"] = accelerations;
  return out;
}

// A float table as CSV rows, each value as Python's "%.<precision>g" % value gives it (std::to_chars with a
// precision is specified as printf's %g in the C locale; NaN of either sign is "nan", as Python writes it)
py::bytes format_rows(py::array_t<double, py::array::c_style | py::array::forcecast> table, int precision) {
  if (table.ndim() != 2) throw std::invalid_argument("format_rows: the table must be 2-D");
  auto r = table.unchecked<2>();
  const py::ssize_t rows = r.shape(0), cols = r.shape(1);
  std::string out;
  {
    py::gil_scoped_release release;
    out.reserve(static_cast<std::size_t>(rows * cols * (precision + 8)));
    char buf[64];
    for (py::ssize_t i = 0; i < rows; ++i) {
      for (py::ssize_t j = 0; j < cols; ++j) {
        if (j) out.push_back(',');
        const double x = r(i, j);
        if (std::isnan(x)) {
          out.append("nan");
          continue;
        }
        auto res = std::to_chars(buf, buf + sizeof buf, x, std::chars_format::general, precision);
        out.append(buf, res.ptr);
      }
      out.push_back('\n');
    }
  }
  return py::bytes(out);
}

}  // namespace

PYBIND11_MODULE(_engine, m) {
  m.doc() = "micbench's compiled loop (see micbench/fastloop.py)";
  m.def("run", &run, py::arg("plant"), py::arg("controller"), py::arg("loop"), py::arg("progress") = py::none(),
        "Run the sampled loop; returns the per-sample records as arrays (see micbench.fastloop.simulate_compiled).");
  m.def("model_terms", &model_terms, py::arg("spec"), py::arg("q"), py::arg("v"),
        "The engine's model rebuilt from a model spec, at (q, v): M, nle, every frame's placement, Jacobian and acceleration.");
  m.def("format_rows", &format_rows, py::arg("table"), py::arg("precision") = 10,
        "CSV rows of a 2-D float table, byte for byte numpy.savetxt(fmt='%.<precision>g', delimiter=',').");
  m.attr("pinocchio_version") = PINOCCHIO_VERSION;
  // "path=sha256[:16];..." of the Python files this engine mirrors, as setup.py found them (micbench.fastloop
  // refuses the engine when one has changed since); empty for a build outside setup.py
  m.attr("mirrored_sources") = MICBENCH_MIRRORED_SOURCES;
}
