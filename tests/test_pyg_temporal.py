"""gconv_gru_apply against the real PyTorch Geometric Temporal GConvGRU (skipped where not installed)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
recurrent = pytest.importorskip("torch_geometric_temporal.nn.recurrent")

from mjx_graphrl.policies.recgcn import gconv_gru_apply, params_from_pyg_temporal


@pytest.mark.parametrize("k", [1, 2, 3, 6])
@pytest.mark.parametrize("weighted", [False, True])
def test_matches_pyg_temporal_gconv_gru(k, weighted):
  torch.manual_seed(k)
  rng = np.random.default_rng(k)
  n, f, hs = 12, 3, 7
  a = np.triu(rng.random((n, n)) < 0.3, 1)
  a[:, n - 1] = a[n - 1, :] = False  # one isolated node
  i, j = np.nonzero(a)
  senders, receivers = np.concatenate([i, j]).astype(np.int64), np.concatenate([j, i]).astype(np.int64)
  half = rng.uniform(0.5, 2.0, len(i)).astype(np.float32)
  weights = np.concatenate([half, half]) if weighted else None
  x = rng.normal(size=(n, f)).astype(np.float32)
  h = rng.normal(size=(n, hs)).astype(np.float32)

  cell = recurrent.GConvGRU(f, hs, k)
  with torch.no_grad():
    for p in cell.parameters():  # PyG initializes biases to zero: make them matter
      p.normal_(0.0, 0.5)
    expected = cell(torch.from_numpy(x), torch.from_numpy(np.stack([senders, receivers])),
                    None if weights is None else torch.from_numpy(weights), H=torch.from_numpy(h)).numpy()
  state_dict = {key: v.detach().cpu().numpy() for key, v in cell.state_dict().items()}
  params = params_from_pyg_temporal(state_dict)
  out = gconv_gru_apply(params, x, senders.astype(np.int32), receivers.astype(np.int32), h,
                        None if weights is None else weights)
  np.testing.assert_allclose(np.asarray(out), expected, atol=1e-5)
