"""Reports and figures: the analysis report (:mod:`.analysis_report`), plots, the paper's figures, the ablation table."""
