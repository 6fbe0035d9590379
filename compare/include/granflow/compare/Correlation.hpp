// Cross-correlation of real sequences by FFT: the kernel that makes mean squared displacements and velocity
// autocorrelations O(T log T) per trajectory instead of O(T^2) (paper section V; Msd.hpp,
// Autocorrelation.hpp).
//
//   corr(u, v)(m) = sum_i u_i v_{i+m},   m = 0..max_lag,
//
// i over u's indices with i + m inside v (terms beyond either end are zero). By the correlation theorem
// corr(u, v) = IDFT(conj(DFT u) * DFT v) when both are zero padded to N >= len(u) + max_lag (no circular
// wrap-around) and N >= len(v). FFTW r2c/c2r (double); N is rounded up to a product of 2, 3, 5, 7; plans are
// made once per N (FFTW_ESTIMATE) and cached for the process (not thread-safe: one thread at a time).
#pragma once

#include <complex>
#include <cstddef>
#include <span>
#include <vector>

namespace granflow::compare {

// The O(len(u) * max_lag) reference.
std::vector<double> correlate_direct(std::span<const double> u, std::span<const double> v,
                                     std::size_t max_lag);

// By FFT (one FftCorrelator per call; use the class to reuse spectra across many correlations).
std::vector<double> correlate(std::span<const double> u, std::span<const double> v, std::size_t max_lag);

// Smallest N >= n of the form 2^a 3^b 5^c 7^d (FFTW's fast sizes); 1 for n <= 1.
std::size_t fft_size(std::size_t n);

// Many correlations of sequences of one window: forward transforms into numbered spectra, then any linear
// combination sum_j c_j conj(S_{u_j}) S_{v_j} of their products brought back by one inverse transform. The
// sums of a statistic that are linear combinations of correlations (MSD: n, sum dx, sum dx^2) then cost one
// inverse each.
class FftCorrelator {
 public:
  FftCorrelator() = default;
  ~FftCorrelator();
  FftCorrelator(const FftCorrelator&) = delete;
  FftCorrelator& operator=(const FftCorrelator&) = delete;

  // Sets the transform for start-side sequences of length <= u_length, end-side sequences of length <=
  // v_length and lags 0..max_lag (N = fft_size(max(u_length + max_lag, v_length))), with room for `spectra`
  // spectra. Keeps allocations between calls.
  void prepare(std::size_t u_length, std::size_t v_length, std::size_t max_lag, int spectra);
  std::size_t size() const { return n_; }          // N
  std::size_t bins() const { return n_ / 2 + 1; }  // complex values of a spectrum
  std::size_t max_lag() const { return max_lag_; }

  // Spectrum `slot` = DFT of x[0..n) zero padded to N (n <= N).
  void forward(const double* x, std::size_t n, int slot);
  // product = 0;  product += c conj(S_u) S_v;  out[m] = IDFT(product)[m] / N for m < count (<= max_lag + 1).
  void clear_product();
  void add_product(int u, int v, double c);
  void inverse_product(double* out, std::size_t count);

 private:
  void reserve(std::size_t n, int spectra);
  std::size_t n_ = 0, max_lag_ = 0, stride_ = 0;
  std::size_t capacity_n_ = 0;
  int capacity_spectra_ = 0;
  double* real_ = nullptr;                   // [capacity_n_] (fftw_malloc)
  std::complex<double>* spectra_ = nullptr;  // [capacity_spectra_ * stride_] (fftw_malloc)
  std::complex<double>* product_ = nullptr;  // [stride_] (fftw_malloc)
  const void* plans_ = nullptr;              // the cached FFTW plans of size n_
};

}  // namespace granflow::compare
