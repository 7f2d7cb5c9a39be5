"""Configuration: validated, frozen parameter dataclasses (:mod:`.specs`) read from TOML
(:mod:`.loader`)."""
from timesim.config.loader import SECTIONS, config_from_dict, dump_toml, load_config
from timesim.config.specs import Config

__all__ = ["SECTIONS", "Config", "config_from_dict", "dump_toml", "load_config"]
