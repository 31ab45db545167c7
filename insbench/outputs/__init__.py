"""What a suite hands its reader: the runs and leaderboard tables, the report with its figures,
the Rerun recordings, and the style they share."""
