"""Skills: robot + task cost + target sampler + the oracle that resolves redundancy."""
from .cache import CacheError, CacheMismatchError
from .config import skill_from_config
from .demonstrations import DemonstrationSkill
from .oracle import OracleSolution, solve_batch
from .oracle_settings import OracleSettings
from .registry import available_skills, load_skill
from .skill import Skill, SkillData

__all__ = ["CacheError", "CacheMismatchError", "DemonstrationSkill", "OracleSettings",
           "OracleSolution", "solve_batch",
           "available_skills", "load_skill", "skill_from_config", "Skill", "SkillData"]
