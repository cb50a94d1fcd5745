"""Campaigns: many predictions at once (Monte Carlo tolerance studies) run on Dask, and
their summaries. Pure of HTTP and of the database."""

from loadsim.campaigns.sampling import sample_generator, sample_parameters
from loadsim.campaigns.spec import Campaign, CampaignSpec, load_campaign

__all__ = ["Campaign", "CampaignSpec", "load_campaign", "sample_generator", "sample_parameters"]
