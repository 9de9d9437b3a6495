"""Model families and the one torch-free runtime they infer with (numpy + numba).

NARMAX (`narmax`, its fitting kernels `narmax_kernels`, the controller's state and horizon
`narmax_runtime`), multi-step and feedforward MLPs (`lagged`), cascade and inverse-motion pairs
(`composite`), GRU (`gru`), linear ARX (`arx`); a model stepped as a plant (`twin`); artifacts
on disk (`artifacts`, checked by `integrity`). Nothing here imports torch: training does
(`workbench.training`).
"""
