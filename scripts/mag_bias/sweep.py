import numpy as np, sys, itertools
from kok import *; from est2 import estimate
data = {w: load(w) for w in REF}
def score(kw):
    errs=[]; rows=[]
    for w,(t,p,R,mb) in data.items():
        ref=-np.array(REF[w]); N=len(t)
        for a,b_ in [(0,N),(0,N//2),(N//2,N),(0,N//3),(N//3,2*N//3),(2*N//3,N)]:
            r=estimate(t[a:b_],p[a:b_],R[a:b_],mb[a:b_],**kw)
            if 'insufficient' in r: errs.append([99,99]); continue
            e=r['b']-ref; errs.append([e[0],e[2]])
    errs=np.abs(np.array(errs))
    return errs.max(), np.sqrt((errs**2).mean()), errs[[0,6,12]].max()
for kw in eval(sys.argv[1]):
    print(kw, 'max %.2f rms %.2f wholemax %.2f'%score(kw), flush=True)
