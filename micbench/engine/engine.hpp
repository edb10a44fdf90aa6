// micbench's compiled engine: what its two translation units share (_engine.cpp: the plant, the sensors, the loop, the
// bindings; _engine_laws.cpp: the built-in laws and the 3-D record). Two units so that the install compiles them on two
// cores at once.
#pragma once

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
#if __has_include(<pinocchio/math.hpp>)  // matrixToRpy
#include <pinocchio/math.hpp>
#else
#include <pinocchio/math/rpy.hpp>
#endif
#if __has_include(<pinocchio/spatial.hpp>)  // log3, Jlog3
#include <pinocchio/spatial.hpp>
#else
#include <pinocchio/spatial/explog.hpp>
#endif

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


namespace py = pybind11;
using Eigen::MatrixXd;
using Eigen::VectorXd;
using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
typedef Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> RowMatrixXd;

namespace micbench_engine {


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
  typedef pinocchio::JointModelMimicTpl<Scalar, Options, ::micbench_engine::JointCollectionTpl> JointModelMimic;
  typedef pinocchio::JointDataMimicTpl<Scalar, Options, ::micbench_engine::JointCollectionTpl> JointDataMimic;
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

inline double wrap_angle(double a) {
  // Python's (a + pi) % (2 pi) - pi: the remainder takes the divisor's sign
  const double two_pi = 2.0 * M_PI;
  double r = std::fmod(a + M_PI, two_pi);
  if (r != 0.0 && (r < 0.0) != (two_pi < 0.0)) r += two_pi;
  return r - M_PI;
}

inline std::string fmt3(double t) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.3f", t);
  return buf;
}

inline std::string fmtg(double x) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%g", x);
  return buf;
}

// seconds since ``start`` (the loop's own profile: plant, controller, record)
inline double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

struct NumericalFailure : std::runtime_error { using std::runtime_error::runtime_error; };

// the model, rebuilt from the Python model's joints, bodies and frames (same order, same ids; _engine.cpp)
Model build_model(const py::dict & spec);

// M, the nonlinear terms, joint placements and Jacobians, frame placements and the bias accelerations at (q, v)
// (_engine.cpp, where the two passes are explained)
void dynamics_terms(const Model & model, Data & data, const VectorXd & q, const VectorXd & v, const VectorXd & zero);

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

// the mass matrix from the upper triangle crba fills (plant/model.py's symmetric_mass_matrix)
inline MatrixXd symmetric_mass_matrix(const Data & data) {
  MatrixXd H = data.M;
  H.triangularView<Eigen::StrictlyLower>() = H.transpose();
  return H;
}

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

  // the planar task terms of every end-effector: poses (n_arms, 3), J (3 n_arms, n), bias (3 n_arms) (_engine.cpp)
  void ee_terms(MatrixXd & poses, MatrixXd & J, VectorXd & bias);
};

// --- the built-in laws and the 3-D record, compiled apart (_engine_laws.cpp): what the loop calls of them -----------------------

using Mat3 = Eigen::Matrix3d;

// task.py's object_motion: a pose, its rate and acceleration in Euler angles as a rigid body's (p, R, v, omega, a, alpha)
struct Motion { Vec3 p; Mat3 R; Vec3 v, w, a, al; };

struct PlanarLaw;   // Controller: the built-in ic, oic, mic in the plane
struct SpatialLaw;  // Controller3: the built-in ic, oic, mic in 3-D

std::shared_ptr<PlanarLaw> make_planar_law(const py::dict & spec);
// one sample: the command (before limits) and the contact-force estimate; ``state`` in place
VectorXd planar_law_step(PlanarLaw & law, double t, const VectorXd & q, const VectorXd & v, const Vec3 & x, const Vec3 & xd,
                         const std::vector<VectorXd> & grasp_forces, const Vec3 & true_force, VectorXd & state, const Vec3 & x_des,
                         const Vec3 & xd_des, const Vec3 & xdd_des, const VectorXd & xt_des, const VectorXd & vt_des,
                         const VectorXd & at_des, Vec3 & Fc_hat);
struct SpatialLog;  // SpatialRecord._log's twin

std::shared_ptr<SpatialLaw> make_spatial_law(const py::dict & spec);
// one sample: the command (before limits) and the contact-force estimate; ``state`` in place
VectorXd spatial_law_step(SpatialLaw & law, double t, const VectorXd & q, const VectorXd & v, const VectorXd & x,
                          const VectorXd & xd, const std::vector<VectorXd> & grasp_forces, const VectorXd & true_force,
                          VectorXd & state, const Vec6 & x_des, const Vec6 & xd_des, const Vec6 & xdd_des, VectorXd & Fc_hat);

std::shared_ptr<SpatialLog> make_spatial_log(const py::dict & spec);
int spatial_log_columns(const SpatialLog & log);
int spatial_log_bodies(const SpatialLog & log);
bool spatial_log_base_moves(const SpatialLog & log);
// row k (the logged columns, NaN for the residuals) and the bodies' residual terms (n_bodies x (e, ed, edd, F) x 6)
void spatial_log_row(const SpatialLog & log, int k, double t, const VectorXd & x, const VectorXd & xd, const VectorXd & xdd,
                     const VectorXd & Fc, const VectorXd & Fc_est, double drift, const VectorXd & u, const VectorXd & u_cmd,
                     const std::vector<Motion> & ee, const std::vector<VectorXd> & forces, const Motion * base,
                     const MatrixXd & contact_points, double * row, double * terms);

}  // namespace micbench_engine
