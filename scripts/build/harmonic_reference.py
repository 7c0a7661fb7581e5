"""Write a K-harmonic copy of a reference gait as a CSV (nao_cpg_env.devtools.harmonic_reference)."""


from nao_cpg_env.devtools.harmonic_reference import main

main()
