"""Evaluation of robot trajectories (ours or other tools'), comparisons, and the MuJoCo cross-check."""

from umr_pin.evaluate.report import (
    ClipReport,
    EvalSettings,
    RobotEvaluator,
    evaluate,
    format_table,
    summarize,
)

__all__ = ["ClipReport", "EvalSettings", "RobotEvaluator", "evaluate", "format_table", "summarize"]
