"""GRU and LSTM forecasters: a recurrent cell, a linear read-out to 24 joints (report 3.2.2)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from stages.core.params import at_least, fraction, positive
from stages.models.forecast import Forecaster, State


@dataclass(frozen=True)
class RNNConfig:
    """A recurrent forecaster and its next-step L1/Adam training (report 5.1.2 best configs)."""

    hidden: int = at_least(1)  # hidden state size H (search space 16, 32, 48)
    layers: int = at_least(1)  # stacked recurrent layers L (search space 1, 2, 3)
    lr: float = positive()  # Adam learning rate (search space 1e-5 .. 1e-3)
    epochs: int = at_least(1)  # report: 500
    dropout: float = fraction(0.0, lt=1)  # between layers; on the read-out input when layers == 1
    batch_size: int = at_least(0, default=5)  # sequences per Adam step; 0: full batch
    patience: int = at_least(0, default=0)  # early stopping on validation loss; 0: off
    residual: bool = True  # read-out predicts the change from the last step (not in the report)


class RNNForecaster(Forecaster):
    """Cell (GRU or LSTM) over normalized joints (B, T, F) -> Linear(H, F) next-step prediction."""

    def __init__(self, cell: str, n_features: int, hidden: int, layers: int, dropout: float = 0.0,
                 residual: bool = True):
        super().__init__()
        kinds = {"gru": nn.GRU, "lstm": nn.LSTM}
        if cell not in kinds:
            from stages.core.errors import ParamsError

            raise ParamsError(f"rnn cell '{cell}' unknown; choose gru or lstm")
        self.cell = cell
        between = dropout if layers > 1 else 0.0
        self.rnn = kinds[cell](n_features, hidden, layers, batch_first=True, dropout=between)
        self.drop = nn.Dropout(dropout if layers == 1 else 0.0)
        self.read = nn.Linear(hidden, n_features)
        self.residual = residual
        self.min_history = 1

    def _out(self, h: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        o = self.read(self.drop(h))
        return o + x if self.residual else o

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.rnn(x)  # (B, T, H)
        return self._out(h, x)

    def _pack(self, state: State) -> tuple[torch.Tensor, ...]:
        return state if isinstance(state, tuple) else (state,)

    def _unpack(self, state: tuple[torch.Tensor, ...]) -> State:
        return state if self.cell == "lstm" else state[0]

    def start(self, x: torch.Tensor) -> tuple[torch.Tensor, State]:
        hs, _ = self.rnn(x.unsqueeze(0))  # outputs of the last layer (1, T, H)
        states: list[tuple[torch.Tensor, ...]] = []
        state = None
        for t in range(x.shape[0]):  # every layer's state after each step
            _, state = self.rnn(x[t].view(1, 1, -1), state)
            states.append(self._pack(state))
        stacked = tuple(torch.cat([s[k] for s in states], dim=1) for k in range(len(states[0])))
        return self._out(hs[0], x), stacked  # states (L, T, H) per tensor

    def step(self, y: torch.Tensor, state: State) -> tuple[torch.Tensor, State]:
        h, new = self.rnn(y.unsqueeze(1), self._unpack(state))  # (N, 1, H)
        return self._out(h[:, 0], y), self._pack(new)
