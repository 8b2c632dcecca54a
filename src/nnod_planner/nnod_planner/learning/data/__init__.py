"""The expert dataset: nnod-collect's races as MCAP bags + manifest.json, and their reader.

One job per module:
  config   what defines a dataset (CollectConfig; NoisyConfig, the noisy-partial variant) and
           the game, costs and track it implies
  races    one randomised race of the demonstrator against the rival (`simulate`)
  bags     the files: a race as a bag (`write_bag`, with the noisy observation model) and back
           (`read_bag` -> Episode), the manifest, a whole folder (`load_dataset`)
  collect  nnod-collect: races into a folder (resumable, parallel workers) and its CLI
  windows  the training view: fixed-length windows, the races' filled states and opinion
           contexts, normalisation statistics
The names below are the dataset's API as one namespace (`from nnod_planner.learning import
data as D`, as the tests use it); modules import a name from the module that defines it.
"""
from race_sim.timing import DT  # noqa: F401 - the dataset's tick (s)

from .bags import Episode, bag_name, load_dataset, manifest_path, read_bag, read_manifest, write_bag
from .collect import build_parser, collect, collect_one, main
from .config import CARS, DT_NS, FORMAT, VERSION, CollectConfig, NoisyConfig, cost_params, race_game, race_track
from .races import demonstrator, race_draws, simulate
from .windows import (Windows, concat_windows, epoch_order, filled_races, interacting, make_windows,
                      normalisation_stats, opinion_context, pad_windows, ticks_per_step)

__all__ = [
    "DT", "CARS", "DT_NS", "FORMAT", "VERSION", "CollectConfig", "NoisyConfig", "cost_params", "race_game",
    "race_track", "race_draws", "demonstrator", "simulate", "Episode", "bag_name", "write_bag", "read_bag",
    "manifest_path", "read_manifest", "load_dataset", "collect_one", "collect", "build_parser", "main", "Windows",
    "make_windows", "concat_windows", "pad_windows", "filled_races", "opinion_context", "normalisation_stats",
    "interacting", "epoch_order", "ticks_per_step",
]
