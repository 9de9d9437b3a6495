"""Training: Levenberg–Marquardt, Adam and simulation-error schedules that fit the model
families of `workbench.models` on dataset versions; the only package that imports torch
(`torch_models` holds the torch twins of the models' numpy runtimes)."""
