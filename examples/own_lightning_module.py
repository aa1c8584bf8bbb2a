import lightning as L
import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger

import torchmanifold as tm
from torchmanifold.manifold import FitSettings, heldout_error, prepare_fit, prepare_graph
from torchmanifold.manifold.lightning import AutogradFitModule
from torchmanifold.pipeline import split_edges

torch.set_num_threads(1)

# data, a neighbour graph with 10 % of its pairs held out, and the prepared fit (features, Θ0)
data = tm.load_skill("arm3_min_norm").dataset(n=100, seed=0)
states, graph = prepare_graph(data)
train_graph, held = split_edges(graph, 0.1, seed=0)
settings = FitSettings(d=2, num_kernels=10, solver="autograd", restarts=1)
problem = prepare_fit(data, settings, graph=train_graph)


class ReachSkill(AutogradFitModule):
    """Your own LightningModule: it holds a TangentSpaceModel and the library fits it."""

    def __init__(self, problem):
        model = problem.model(problem.theta0[0])             # a TangentSpaceModel (nn.Module)
        super().__init__(problem, models=model)              # fitted in place, from its Θ
        self.model = model

    def on_train_epoch_end(self):
        super().on_train_epoch_end()                         # gauge step, stationarity, stop
        self.log("heldout_error", heldout_error(self.model, states.to(self.model.centres), held))


module = ReachSkill(problem)
checkpoints = ModelCheckpoint(dirpath="checkpoints", monitor="train/objective_best")
trainer = L.Trainer(max_epochs=100, accelerator="cpu", logger=CSVLogger("logs"),
                    callbacks=[checkpoints], enable_progress_bar=False)
trainer.fit(module, train_dataloaders=module.edges_dataloader())

fit = module.history()
print("fit", fit.iterations, "epochs, converged", fit.converged, "stationarity",
      f"{fit.stationarity:.2e}")
print("heldout", f"{float(trainer.callback_metrics['heldout_error']):.3e}")
# a standard Lightning checkpoint: its state dict loads into a fresh module
best = torch.load(checkpoints.best_model_path, weights_only=False)["state_dict"]
fresh = ReachSkill(problem)
fresh.load_state_dict(best)
print("restored", torch.equal(fresh.model.theta, module.model.theta))
module.fitted_models()[0].save("model.pt")                   # a plain TangentSpaceModel file
