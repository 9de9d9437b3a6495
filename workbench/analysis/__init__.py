"""The analysis a system-identification user expects of an identified model (numpy only).

``fit`` (NRMS, range-normalised RMS, fit %), ``residuals`` (auto- and cross-correlation with
95 % bounds), ``bla`` (the robust best linear approximation from a periodic multisine, with its
noise and nonlinear-distortion levels), ``bode`` (the model's linearised frequency response),
``order`` (ARX order selection by AIC and FPE), ``covariance`` (σ²(JᵀJ)⁻¹ summaries),
``report`` (the whole analysis of one evaluation, JSON and Markdown) and ``figures``
(matplotlib, imported only when figures are asked for).
"""
