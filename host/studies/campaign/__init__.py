"""``canarm faults``: a fault campaign through the bench, one run per fault type and level.

:mod:`.runs` says which runs and how they are judged, :mod:`.execution` runs and classifies
them (resumably), :mod:`.report` writes report.md.
"""

from host.studies.campaign.execution import FAULTS_COLUMNS, classify, execute, run_campaign
from host.studies.campaign.report import write_report
from host.studies.campaign.runs import (
    FOLLOWING_ERROR_RAD,
    STATUSES,
    SURVIVE_ERROR_M,
    CampaignRun,
    campaign,
    scenario_text,
)

__all__ = [
    "FAULTS_COLUMNS",
    "FOLLOWING_ERROR_RAD",
    "STATUSES",
    "SURVIVE_ERROR_M",
    "CampaignRun",
    "campaign",
    "classify",
    "execute",
    "run_campaign",
    "scenario_text",
    "write_report",
]
