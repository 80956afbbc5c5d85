"""The example of docs/python.md: a random policy in the Gymnasium environment, then a Python
policy and the project's frontier agent through the project's evaluator, side by side.

    python docs/python_example.py [--limit 10]
"""
import argparse, tempfile
import numpy as np
import sscnav

ap = argparse.ArgumentParser()
ap.add_argument("--limit", type=int, default=10)
limit = ap.parse_args().limit

env = sscnav.ObjectNavEnv(episodes="data/episodes/test.json", camera=(160, 120), max_steps=500)
obs, info = env.reset(seed=0)
print(f"episode {info['episode_id']}: find a {info['category']}, {info['geodesic_distance']:.2f} m away")
done = False
while not done:  # random moves; stop once the target covers a tenth of the frame
    seen = (obs["semantic"] == sscnav.TARGET_CHANNELS[obs["objectgoal"][0]]).mean()
    action = sscnav.STOP if seen > 0.1 else env.action_space.sample()
    obs, reward, terminated, truncated, info = env.step(action)
    done = terminated or truncated
print(f"ended by {info['stop_reason']} after {info['steps']} steps: success {info['success']}, SPL {info['spl']:.3f}")

class Wander:
    """Mostly forward, sometimes a turn, seeded per episode by the evaluator."""
    name = "python-wander"
    def reset(self, start):
        self.rng = np.random.default_rng(start["seed"])
    def act(self, obs):
        return 0 if self.rng.random() < 0.7 else int(self.rng.integers(1, 8))

out = tempfile.mkdtemp()
rows = [sscnav.evaluate(p, episodes="data/episodes/test.json", out=f"{out}/{p.name}", limit=limit)
        for p in (Wander(), sscnav.agents.Frontier())]
print(sscnav.side_by_side(rows))
