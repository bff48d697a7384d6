// Pinocchio's own inverse dynamics (pinocchio::rnea) behind a C ABI of raw double pointers, so that a compiled
// control tick (numba) calls it with no Python in between. Built by itech_arm.dynamics.native (at set-up, or
// lazily at first use into a cache directory) against the Pinocchio headers of the installed `pin` wheel; the
// model is the Python model itself, passed through Pinocchio's own serialization (Model::saveToString in
// Python, Model::loadFromString here: every field, the payload and the armature included).
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <exception>
#include <string>

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/serialization.hpp>

namespace
{
  struct Handle
  {
    pinocchio::Model model;
    pinocchio::Data data;
    Eigen::VectorXd zero; // (nv,): forwardKinematics' joint accelerations
  };

  thread_local std::string last_error;
} // namespace

#define ITECH_API extern "C" __attribute__((visibility("default")))

// The ABI's version: the Python side refuses a library of another one.
ITECH_API int64_t itech_rnea_abi(void)
{
  return 2;
}

// A model from Pinocchio's text serialization (`len` bytes at `text`) and its data; null on failure
// (itech_rnea_error tells why).
ITECH_API void * itech_rnea_create(const char * text, int64_t len)
{
  try
  {
    Handle * h = new Handle();
    h->model.loadFromString(std::string(text, static_cast<std::size_t>(len)));
    h->data = pinocchio::Data(h->model);
    h->zero = Eigen::VectorXd::Zero(h->model.nv);
    return h;
  }
  catch (const std::exception & e)
  {
    last_error = e.what();
  }
  catch (...)
  {
    last_error = "unknown error";
  }
  return nullptr;
}

ITECH_API const char * itech_rnea_error(void)
{
  return last_error.c_str();
}

ITECH_API void itech_rnea_free(void * handle)
{
  delete static_cast<Handle *>(handle);
}

// The model's nq and nv.
ITECH_API int64_t itech_rnea_nq(void * handle)
{
  return static_cast<Handle *>(handle)->model.nq;
}

ITECH_API int64_t itech_rnea_nv(void * handle)
{
  return static_cast<Handle *>(handle)->model.nv;
}

// tau = RNEA(q, v, a) (N m): q (nq,) rad, v (nv,) rad/s, a (nv,) rad/s^2, tau (nv,), all contiguous doubles.
// pinocchio::rnea on the handle's model and data, its result data.tau copied into tau.
ITECH_API void itech_rnea(void * handle, const double * q, const double * v, const double * a, double * tau)
{
  Handle & h = *static_cast<Handle *>(handle);
  const Eigen::Index nq = h.model.nq, nv = h.model.nv;
  pinocchio::rnea(
    h.model, h.data, Eigen::Map<const Eigen::VectorXd>(q, nq), Eigen::Map<const Eigen::VectorXd>(v, nv),
    Eigen::Map<const Eigen::VectorXd>(a, nv));
  std::memcpy(tau, h.data.tau.data(), static_cast<std::size_t>(nv) * sizeof(double));
}

// pinocchio::forwardKinematics(model, data, q, v, 0) on the handle's model and data (q (nq,) rad, v (nv,) rad/s),
// then what it computed copied out for every joint k = 1 .. njoints - 1, to the addresses in `out` (eight per joint,
// in this order): liMi[k]'s rotation (9 doubles, column-major) and translation (3), oMi[k]'s rotation and translation,
// v[k]'s linear and angular parts (3 each, m/s and rad/s), a[k]'s (m/s^2, rad/s^2). The caller's addresses are the
// views of a Python pinocchio.Data's arrays: that data then holds what pin.forwardKinematics would have left there.
ITECH_API void itech_forward_kinematics(void * handle, const double * q, const double * v, const int64_t * out)
{
  Handle & h = *static_cast<Handle *>(handle);
  const Eigen::Index nq = h.model.nq, nv = h.model.nv;
  pinocchio::forwardKinematics(
    h.model, h.data, Eigen::Map<const Eigen::VectorXd>(q, nq), Eigen::Map<const Eigen::VectorXd>(v, nv), h.zero);
  const auto put = [&out](int64_t i, const double * from, std::size_t n)
  { std::memcpy(reinterpret_cast<double *>(out[i]), from, n * sizeof(double)); };
  for (int k = 1; k < h.model.njoints; ++k)
  {
    const int64_t i = 8 * (k - 1);
    put(i, h.data.liMi[k].rotation().data(), 9);
    put(i + 1, h.data.liMi[k].translation().data(), 3);
    put(i + 2, h.data.oMi[k].rotation().data(), 9);
    put(i + 3, h.data.oMi[k].translation().data(), 3);
    put(i + 4, h.data.v[k].linear().data(), 3);
    put(i + 5, h.data.v[k].angular().data(), 3);
    put(i + 6, h.data.a[k].linear().data(), 3);
    put(i + 7, h.data.a[k].angular().data(), 3);
  }
}
