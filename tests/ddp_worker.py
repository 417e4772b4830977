"""Run under torchrun: train a tiny job, then check that every rank holds the same weights."""
import json
import sys

import torch
import torch.distributed as dist

from br_sdk.learn.jobs import load_job
from br_sdk.learn.trainer import Trainer

job = load_job(sys.argv[1])
tr = Trainer(job, progress=False, log=lambda *a: None)
before = torch.cat([p.detach().reshape(-1) for p in tr.net.parameters()]).clone()
tr.run()
flat = torch.cat([p.detach().reshape(-1) for p in tr.net.parameters()]).to(tr.device)  # rank 0's went to the CPU
gathered = [torch.zeros_like(flat) for _ in range(dist.get_world_size())]
dist.all_gather(gathered, flat)
if dist.get_rank() == 0:
    diff = max(float((g - gathered[0]).abs().max()) for g in gathered)
    with open(sys.argv[2], "w") as f:
        json.dump({"world": dist.get_world_size(), "max_rank_diff": diff, "moved": float((flat - before).abs().max()),
                   "steps": tr.step, "backend": dist.get_backend(), "device": str(tr.device)}, f)
dist.destroy_process_group()
