#include "granflow/compare/Correlation.hpp"

#include <fftw3.h>

#include <algorithm>
#include <cstring>
#include <new>
#include <stdexcept>
#include <unordered_map>

namespace granflow::compare {

namespace {

// FFTW plans per transform size, made once (FFTW_ESTIMATE: no timing runs, so many sizes stay cheap) on
// scratch arrays from fftw_malloc and executed with the new-array interface on other fftw_malloc'd arrays
// (same alignment, as FFTW requires). Process-wide, not thread-safe.
struct Plans {
  fftw_plan r2c = nullptr;
  fftw_plan c2r = nullptr;
};

class PlanCache {
 public:
  ~PlanCache() {
    for (auto& [n, p] : plans_) {
      fftw_destroy_plan(p.r2c);
      fftw_destroy_plan(p.c2r);
    }
  }
  const Plans& get(std::size_t n) {
    auto it = plans_.find(n);
    if (it != plans_.end()) return it->second;
    double* r = fftw_alloc_real(n);
    fftw_complex* c = fftw_alloc_complex(n / 2 + 1);
    if (!r || !c) throw std::bad_alloc();
    const int ni = static_cast<int>(n);
    Plans p;
    p.r2c = fftw_plan_dft_r2c_1d(ni, r, c, FFTW_ESTIMATE);
    p.c2r = fftw_plan_dft_c2r_1d(ni, c, r, FFTW_ESTIMATE);
    fftw_free(r);
    fftw_free(c);
    if (!p.r2c || !p.c2r) throw std::runtime_error("FFTW could not plan a transform");
    return plans_.emplace(n, p).first->second;
  }

 private:
  std::unordered_map<std::size_t, Plans> plans_;
};

PlanCache& plan_cache() {
  static PlanCache cache;
  return cache;
}

fftw_complex* as_fftw(std::complex<double>* p) {
  return reinterpret_cast<fftw_complex*>(p);
}

}  // namespace

std::size_t fft_size(std::size_t n) {
  if (n <= 1) return 1;
  for (std::size_t m = n;; ++m) {
    std::size_t r = m;
    for (std::size_t p : {2, 3, 5, 7})
      while (r % p == 0) r /= p;
    if (r == 1) return m;
  }
}

std::vector<double> correlate_direct(std::span<const double> u, std::span<const double> v,
                                     std::size_t max_lag) {
  std::vector<double> out(max_lag + 1, 0.0);
  for (std::size_t m = 0; m <= max_lag; ++m) {
    double s = 0;
    for (std::size_t i = 0; i < u.size() && i + m < v.size(); ++i) s += u[i] * v[i + m];
    out[m] = s;
  }
  return out;
}

std::vector<double> correlate(std::span<const double> u, std::span<const double> v, std::size_t max_lag) {
  std::vector<double> out(max_lag + 1, 0.0);
  if (u.empty() || v.empty()) return out;
  // Lags beyond len(v) - 1 are zero; only the others need transforms.
  const std::size_t lags = std::min(max_lag, v.size() - 1);
  FftCorrelator fc;
  fc.prepare(u.size(), v.size(), lags, 2);
  fc.forward(u.data(), u.size(), 0);
  fc.forward(v.data(), v.size(), 1);
  fc.clear_product();
  fc.add_product(0, 1, 1.0);
  fc.inverse_product(out.data(), lags + 1);
  return out;
}

FftCorrelator::~FftCorrelator() {
  fftw_free(real_);
  fftw_free(spectra_);
  fftw_free(product_);
}

void FftCorrelator::reserve(std::size_t n, int spectra) {
  if (n > capacity_n_) {
    fftw_free(real_);
    fftw_free(spectra_);
    fftw_free(product_);
    real_ = nullptr;
    spectra_ = product_ = nullptr;
    capacity_spectra_ = 0;
    capacity_n_ = std::max(n, capacity_n_ + capacity_n_ / 2);
    stride_ =
        (capacity_n_ / 2 + 1 + 7) / 8 * 8;  // 128-byte steps: every spectrum keeps fftw_malloc's alignment
    real_ = fftw_alloc_real(capacity_n_);
    product_ = reinterpret_cast<std::complex<double>*>(fftw_alloc_complex(stride_));
    if (!real_ || !product_) throw std::bad_alloc();
  }
  if (spectra > capacity_spectra_) {
    fftw_free(spectra_);
    capacity_spectra_ = spectra;
    spectra_ = reinterpret_cast<std::complex<double>*>(
        fftw_alloc_complex(stride_ * static_cast<std::size_t>(capacity_spectra_)));
    if (!spectra_) throw std::bad_alloc();
  }
}

void FftCorrelator::prepare(std::size_t u_length, std::size_t v_length, std::size_t max_lag, int spectra) {
  n_ = fft_size(std::max<std::size_t>({u_length + max_lag, v_length, 2}));
  max_lag_ = max_lag;
  reserve(n_, std::max(spectra, 1));
  plans_ = &plan_cache().get(n_);
}

void FftCorrelator::forward(const double* x, std::size_t n, int slot) {
  if (n > n_ || slot < 0 || slot >= capacity_spectra_)
    throw std::logic_error("FftCorrelator::forward: bad call");
  std::memcpy(real_, x, n * sizeof(double));
  std::fill(real_ + n, real_ + n_, 0.0);
  fftw_execute_dft_r2c(static_cast<const Plans*>(plans_)->r2c, real_,
                       as_fftw(spectra_ + static_cast<std::size_t>(slot) * stride_));
}

void FftCorrelator::clear_product() {
  std::fill(product_, product_ + bins(), std::complex<double>(0, 0));
}

void FftCorrelator::add_product(int u, int v, double c) {
  const std::complex<double>* a = spectra_ + static_cast<std::size_t>(u) * stride_;
  const std::complex<double>* b = spectra_ + static_cast<std::size_t>(v) * stride_;
  const std::size_t B = bins();
  // conj(a) * b written out (std::complex multiplication carries NaN/inf checks that do not vectorise).
  for (std::size_t k = 0; k < B; ++k) {
    const double ar = a[k].real(), ai = a[k].imag(), br = b[k].real(), bi = b[k].imag();
    product_[k] += std::complex<double>(c * (ar * br + ai * bi), c * (ar * bi - ai * br));
  }
}

void FftCorrelator::inverse_product(double* out, std::size_t count) {
  if (count > max_lag_ + 1 || count > n_) throw std::logic_error("FftCorrelator::inverse_product: bad count");
  fftw_execute_dft_c2r(static_cast<const Plans*>(plans_)->c2r, as_fftw(product_),
                       real_);  // destroys product_
  const double scale = 1.0 / static_cast<double>(n_);
  for (std::size_t m = 0; m < count; ++m) out[m] = real_[m] * scale;
}

}  // namespace granflow::compare
