"""Analysis of records: channels and files, metrics, frequency responses, identification, prediction."""
