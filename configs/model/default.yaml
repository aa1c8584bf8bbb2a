# Tangent-space model and its fitting (§III). Names follow tm.fit_manifold.
# manifold dimension, or "auto" (cross-validated elbow, §III-D); K RBF kernels. A skill or robot
# config may set its own defaults (skill.model_defaults: lasa has d = 1, K = 20;
# robot.model_defaults: kuka has d = 4, K = 20), the skill's first; else d = 2, K = 10.
d: ${oc.select:skill.model_defaults.d,${oc.select:robot.model_defaults.d,2}}
num_kernels: ${oc.select:skill.model_defaults.num_kernels,${oc.select:robot.model_defaults.num_kernels,10}}
lam: 1.0e-3            # λ of Eq. 2
restarts: 3            # restarts, the best is kept
init: pca              # "pca": the first restart from aligned local PCA frames, the others random; "random"
neighbours: 6          # initial k of the neighbourhood graph (grown until connected)
space: auto            # neighbours in "task" space, "state" space, or "auto"
solver: als            # a registered solver: "als" (closed-form alternation, Newton steps) or "autograd" (closed-form E-step, autograd Θ-step: module.optimizer)
max_iter: 300          # epochs at most
tol: 1.0e-3            # als: stop when no restart's objective fell by more than tol (relative); autograd: when a Gauss–Newton step predicts at most tol (relative)
batch_size: 512        # autograd with module.optimizer=adam: edges per minibatch
lr: 0.02               # autograd with module.optimizer=adam: Adam learning rate

# the LightningModule that runs the solver's iterations under trainer.fit; tm.fit_manifold
# builds the problem, Θ0 and the settings (prepare_fit) and hands them to it
module:
  # fit_module: ManifoldFitModule for "als", AutogradFitModule for "autograd"
  _target_: torchmanifold.manifold.lightning.fit_module
  _partial_: true
  # autograd options, the same defaults as tm.fit_manifold's (FitSettings)
  optimizer: lbfgs     # the Θ-step: "lbfgs" (full batch, strong Wolfe) or "adam" (minibatches)
  gauge_step: true     # closed-form gauge step after each epoch
  precondition: true   # the Θ-step in preconditioned coordinates (L-BFGS: Kronecker, Adam: whitened features)
