"""Paper-layout tables and figures from the metrics of experiments (:mod:`.experiments`, :mod:`.tables`,
:mod:`.figures`); :func:`pipeline.report.write.write_report` writes them under one folder."""
