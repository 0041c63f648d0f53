"""Tasks: task files (steps over skills, ``finally`` steps, ``verify`` checks), the runner
and the report.

    from labarm.cell import SimCell
    from labarm.tasks import find_task, run_task

    task = find_task("place_book")                 # shipped in labarm/tasks/library, or a path
    cell = SimCell.from_scenario(task.scenario, quick=True)
    res = run_task(task, cell)
    print(res.status.name, res.reason, [(s.label, s.status.value) for s in res.steps])

See docs/tasks.md for the file format and ``labarm run``.
"""

from labarm.tasks.runner import StepResult, TaskContext, TaskResult, run_task
from labarm.tasks.spec import CHECKS, SKILLS, Check, Step, Task, check_names, find_task, load_task, shipped_tasks, task_from_dict
from labarm.tasks.verify import CheckResult

__all__ = [
    "Task",
    "Step",
    "Check",
    "SKILLS",
    "CHECKS",
    "load_task",
    "task_from_dict",
    "find_task",
    "shipped_tasks",
    "check_names",
    "TaskContext",
    "StepResult",
    "CheckResult",
    "TaskResult",
    "run_task",
]
